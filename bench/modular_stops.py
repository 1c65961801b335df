"""How a modular row's episodes end, from one spawn (what docs/NAVIGATION.md quotes).

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/modular_stops.py --row Modular-CNN --houses 0:14 --spawn T30
    .venv/bin/python bench/modular_stops.py --row Modular-CNN --set '{"CORE_SHARE": 0.7}'

For the houses ``A:B`` of the sorted val split, sorts every episode by how it ended: stopped
within 0.5 m of the target region (d_T <= 0.5), or stopped farther on a sure target, on the
fallback's weak guess or on neither (no frontier left); or not stopped with a sure target
mapped, a weak one, or nothing. Per group: its share, accuracy (``--ckpt``'s vqa.pt, the
paper's VQA by default), mean d_T, how many ever came within 0.5 m of the region, how far the
centroid of what the agent mapped as the target lies from the true object (median), the mean
share of those mapped pixels within 0.5 m of the object's box, the agent's final distance to
the object's centre (median) and how many bumped STUCK_BUMPS times once a target was mapped
(the stuck rule's count; the rule also needs the agent within STUCK_RADIUS). It tells a false
detection (mapped far from the object) from a true one the agent stopped short of. ``--set``
patches constants of eqa.rollout.modular, as in bench/modular_val.py. One process, one core:
about 5 minutes for Modular-CNN on 14 houses.
"""

from __future__ import annotations

import numpy as np

from eqa.evaluate.nav import episode_metrics
from eqa.rollout import modular
from eqa.rollout.episodes import HouseJob, RolloutWorker
from modular_common import one_spawn, parser, patched_worker, val_houses

NEAR = 0.5  # metres from the target region
GROUPS = (
    ("stopped within 0.5 m", lambda g: g["stopped"] & g["in_margin"]),
    ("stopped short, sure target", lambda g: g["stopped"] & ~g["in_margin"] & g["sure"]),
    ("stopped short, weak guess", lambda g: g["stopped"] & ~g["in_margin"] & g["weak"]),
    ("stopped short, neither", lambda g: g["stopped"] & ~g["in_margin"] & ~g["sure"] & ~g["weak"]),
    ("not stopped, sure target", lambda g: ~g["stopped"] & g["sure"]),
    ("not stopped, weak guess", lambda g: ~g["stopped"] & g["weak"]),
    ("not stopped, nothing", lambda g: ~g["stopped"] & ~g["sure"] & ~g["weak"]),
)


def mapped(m, box) -> tuple[float, float]:
    """Metres from the mapped target's centroid to the object's centre, and the share of the
    mapped pixels within 0.5 m of its box (NaN when nothing was mapped)."""
    t = m.target if m.target.sum() >= modular.TARGET_PIXELS or m.weak is None else m.weak
    ti, tj = np.nonzero(t)
    if not len(ti):
        return float("nan"), float("nan")
    w = t[ti, tj]
    cx, cy = m.centre(np.average(ti, weights=w), np.average(tj, weights=w))
    px, py = m.centre(ti, tj)
    dx = np.maximum(0, np.maximum(box[0] - px, px - box[3]))
    dy = np.maximum(0, np.maximum(box[1] - py, py - box[4]))
    ox, oy = (box[0] + box[3]) / 2, (box[1] + box[4]) / 2
    return float(np.hypot(cx - ox, cy - oy)), float((w * (np.hypot(dx, dy) <= 0.5)).sum() / w.sum())


def main() -> None:
    ap = parser(__doc__, "0:14")
    one_spawn(ap, "T30")
    args = ap.parse_args()
    w = patched_worker(args)
    started = {}
    real = RolloutWorker._start_agents

    def keep(self, job, runs):  # the agents and their episodes, to read the maps at the end
        started["agents"], started["runs"] = real(self, job, runs), runs
        return started["agents"]

    RolloutWorker._start_agents = keep
    rows = []
    for hid in val_houses(w.dataset, args.houses):
        qs = [q["id"] for q in w.dataset["questions"].get(hid, [])]
        episodes = w.run_house(HouseJob(hid, qs, [args.spawn], [args.row]))[0]
        agent = started["agents"][args.row]
        for run, e in zip(started["runs"], episodes, strict=True):
            assert run.q["id"] == e.question
            m = agent.maps[run.slot]
            box = next(b["box"] for b in run.q["bbox"] if b["type"] == "object")
            sure = m.target.sum() >= modular.TARGET_PIXELS  # read after --set patched them
            weak = not sure and m.weak is not None and m.weak.sum() >= modular.TARGET_PIXELS
            weak = weak and bool(modular.FALLBACK_AFTER) and m.seen > modular.FALLBACK_AFTER
            x, y, _ = e.poses[-1]
            centre = ((box[0] + box[3]) / 2, (box[1] + box[4]) / 2)
            rows.append({
                "stopped": e.stopped, "in_margin": e.distances[-1] <= NEAR, "sure": sure,
                "weak": weak, "accuracy": episode_metrics(e)["accuracy"],
                "d_T": e.distances[-1], "came_near": min(e.distances) <= NEAR,
                "off": mapped(m, box)[0], "on_box": mapped(m, box)[1],
                "to_object": float(np.hypot(x - centre[0], y - centre[1])),
                "stuck": m.stuck >= modular.STUCK_BUMPS,
            })  # fmt: skip
    g = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    print(f"{args.row} {args.spawn}, val houses {args.houses}, {args.set}: {len(rows)} episodes")
    print(f"  {'':28s} share  acc    d_T  came near  map off  on box  to object  bumps")
    for name, pick in GROUPS:
        s = pick(g)
        if not s.any():
            print(f"  {name:28s} {0:5.1f}%")
            continue
        print(
            f"  {name:28s} {100 * s.mean():5.1f}% {100 * g['accuracy'][s].mean():5.1f}"
            f" {g['d_T'][s].mean():6.2f} {100 * g['came_near'][s].mean():8.0f}%"
            f" {np.nanmedian(g['off'][s]) if np.isfinite(g['off'][s]).any() else np.nan:6.2f} m"
            f" {np.nanmean(g['on_box'][s]) if np.isfinite(g['on_box'][s]).any() else np.nan:7.2f}"
            f" {np.median(g['to_object'][s]):8.2f} m {100 * g['stuck'][s].mean():5.0f}%"
        )


if __name__ == "__main__":
    main()
