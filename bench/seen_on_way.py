"""Did the agent's camera ever show the target on its way, or only not at the end?

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/seen_on_way.py --houses 0:27 --spawn T50 \
        --rows Modular-CNN,Forward-only
    .venv/bin/python bench/seen_on_way.py --houses 0:27 --spawn T50 --rows LSTM+Q-PPO

Runs the rows on the houses ``A:B`` of the sorted val split from one spawn, then renders the
semantic frame of every pose each episode passed through and prints, per row, over the
questions about an object: the share of episodes whose camera showed the target (at least 1% of
a frame's pixels, as the table's %vis) at some pose of the episode ("ever"), in the 5 frames
the answerer sees ("at the end", the table's %vis), and ever but not at the end (the agent saw
it and did not stay or come back), with the accuracy of each group. A learned row's checkpoint
comes from ``--ckpt`` (``nav_lstm-q-ppo.pt`` for LSTM+Q-PPO, ...). ``--set`` patches constants of
eqa.rollout.modular, as in bench/modular_val.py. One process, one core.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eqa.rollout.episodes import VISIBLE_SHARE, HouseJob
from modular_common import one_spawn, parser, patch, val_houses, worker

LEARNED = {
    "LSTM+Q-PPO": "lstm-q-ppo",
    "LSTM+Q-PPO+Look": "lstm-q-ppo",
    "LSTM+Q-DAgger": "lstm-q-dagger",
    "LSTM+Q": "lstm-q",
}


def main() -> None:
    ap = parser(__doc__, "0:27")  # its --row is not read: --rows
    one_spawn(ap, "T50")
    ap.add_argument("--rows", default="Modular-CNN,Forward-only")
    args = ap.parse_args()
    rows = args.rows.split(",")
    patch(json.loads(args.set))
    navs = {r: str(Path(args.ckpt) / f"nav_{LEARNED[r]}.pt") for r in rows if r in LEARNED}
    w = worker(args, navs)
    ds = w.dataset
    by_id = {q["id"]: q for qs in ds["questions"].values() for q in qs}
    got: dict[str, list] = {r: [] for r in rows}
    for hid in val_houses(ds, args.houses):
        qs = [q["id"] for q in ds["questions"].get(hid, [])]
        if not qs:
            continue
        eps = w.run_house(HouseJob(hid, qs, [args.spawn], rows))[0]
        objects = [by_id[e.question]["target"].get("object") for e in eps]
        # every pose of the way, in the house the renderer still holds
        ways = w.object_shares(objects, [e.poses for e in eps])
        for e, obj, way in zip(eps, objects, ways, strict=True):
            if obj is None:
                continue
            ever = way >= VISIBLE_SHARE
            end = e.visible >= VISIBLE_SHARE
            right = int(np.argmax(e.scores)) == e.answer
            got[e.row].append((ever, end, right))
    print(f"spawn {args.spawn}, val houses {args.houses}, questions about an object")
    print(
        "| row | episodes | ever seen | at the end | ever, not at the end | acc: ever / never "
        "| acc: at the end / ever, not at the end |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        a = np.array(got[r], dtype=bool).reshape(-1, 3)
        ever, end, right = a[:, 0], a[:, 1], a[:, 2]
        lost = ever & ~end
        groups = {"ever": ever, "never": ~ever, "end": end, "lost": lost}
        acc = {k: f"{100 * right[m].mean():.1f}%" if m.any() else "-" for k, m in groups.items()}
        print(
            f"| {r} | {len(a)} | {100 * ever.mean():.1f}% | {100 * end.mean():.1f}% | "
            f"{100 * lost.mean():.1f}% | {acc['ever']} / {acc['never']} | {acc['end']} / "
            f"{acc['lost']} |"
        )


if __name__ == "__main__":
    main()
