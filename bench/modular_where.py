"""Where a modular row's episodes go wrong, from one spawn (what docs/NAVIGATION.md quotes).

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/modular_where.py --row Modular-True --houses 0:27 --spawn T50
    .venv/bin/python bench/modular_where.py --row Modular-CNN --set '{"FAR_WEIGHT": 0.5}'

For the houses ``A:B`` of the sorted val split, prints per episode means: accuracy, %stop,
actions, how many were forward moves, how many turns undid the turn before them and how the
turns group into runs of one direction (a run of 10 is 90 degrees), whether the agent ever
entered the target's room or came within the target margin (0.5 m, the region the answerer's
best views are from) and when, and how the episodes that never came near ended.
``--set`` patches constants of eqa.rollout.modular, as in bench/modular_val.py;
``--max-actions`` changes the budget (out of the benchmark's protocol: how many actions the
agent would need). One process, one core.
"""

from __future__ import annotations

import numpy as np

from eqa.evaluate.nav import episode_metrics
from eqa.params import AGENT
from eqa.rollout.episodes import HouseJob
from eqa.sim.agent import FORWARD, TURN_LEFT, TURN_RIGHT
from modular_common import one_spawn, parser, patched_worker, val_houses

NEAR = 0.5  # metres from the target region that count as having come near


def _reversals(actions: list[int]) -> int:
    """Turns that undo the turn just before them (left then right, or right then left)."""
    turns = {(TURN_LEFT, TURN_RIGHT), (TURN_RIGHT, TURN_LEFT)}
    return sum((a, b) in turns for a, b in zip(actions[:-1], actions[1:], strict=True))


def _turn_runs(actions: list[int]) -> list[int]:
    """Lengths of the runs of the same turn, in order (a run of 10 is a 90-degree turn)."""
    runs, prev = [], None
    for a in actions:
        if a in (TURN_LEFT, TURN_RIGHT) and a == prev:
            runs[-1] += 1
        elif a in (TURN_LEFT, TURN_RIGHT):
            runs.append(1)
        prev = a
    return runs


def main() -> None:
    ap = parser(__doc__, "0:27")
    one_spawn(ap, "T50")
    ap.add_argument(
        "--max-actions", type=int, default=AGENT.max_actions,
        help="the episode's action budget (the benchmark's is 100; more asks how far it is)",
    )  # fmt: skip
    args = ap.parse_args()
    w = patched_worker(args)
    ds = w.dataset
    rows, runs = [], []
    for hid in val_houses(ds, args.houses):
        qs = [q["id"] for q in ds["questions"].get(hid, [])]
        job = HouseJob(hid, qs, [args.spawn], [args.row], max_actions=args.max_actions)
        for e in w.run_house(job)[0]:
            d = np.asarray(e.distances, float)
            room = [k for k, r in enumerate(e.rooms) if r == e.target_room]
            near = np.nonzero(d <= NEAR)[0]
            m = episode_metrics(e)
            runs += _turn_runs(e.actions)
            rows.append((m["accuracy"], m["stop"], len(e.actions),
                         sum(act == FORWARD for act in e.actions),
                         room[0] if room else -1, near[0] if len(near) else -1,
                         _reversals(e.actions)))  # fmt: skip
    acc, stop, n, fwd, room, near, rev = np.array(rows, float).T
    never = near < 0
    print(f"{args.row} {args.spawn}, val houses {args.houses}, {args.set}, "
          f"{args.max_actions} actions: {len(rows)} episodes")  # fmt: skip
    print(f"  accuracy {acc.mean():.3f}, stop {stop.mean():.2f}, actions {n.mean():.0f} "
          f"({fwd.mean():.0f} forward; {rev.mean():.0f} turns undo the one before)")  # fmt: skip
    r = np.array(runs)
    bands = ((1, 4), (5, 11), (12, args.max_actions))
    share = [r[(r >= lo) & (r <= hi)].sum() / r.sum() for lo, hi in bands]
    print("  turns in runs of 1-4 / 5-11 / 12 or more: " + " / ".join(f"{x:.2f}" for x in share))
    print(f"  ever in the target's room {np.mean(room >= 0):.2f} (first at action "
          f"{room[room >= 0].mean():.0f}); ever within {NEAR} m {np.mean(~never):.2f}"
          + (f" (first at {near[~never].mean():.0f})" if (~never).any() else ""))  # fmt: skip
    if never.any():
        print(f"  never near: {never.sum()}: stopped {stop[never].mean():.2f}, ever in the room "
              f"{np.mean(room[never] >= 0):.2f}, accuracy {acc[never].mean():.3f}")  # fmt: skip
    if (~never).any():
        print(
            f"  near: {(~never).sum()}: stopped {stop[~never].mean():.2f}, "
            f"accuracy {acc[~never].mean():.3f}"
        )


if __name__ == "__main__":
    main()
