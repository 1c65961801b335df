"""How large the target is in the frames the answerer sees, and how well each size is answered.

Usage (from the repository root, after `make demo` or `make test` made .venv):

    .venv/bin/python bench/view_share.py --houses 0:14 --spawn T10
    .venv/bin/python bench/view_share.py --rows Modular-CNN,Forward-only --spawn T30

Runs the rows on the houses ``A:B`` of the sorted val split from one spawn and prints, per row,
accuracy, the median of the target object's largest pixel share in the 5 answer frames (the
runner's ``visible``), then accuracy per question type in bins of that share. ``--set`` patches
constants of eqa.rollout.modular, as in bench/modular_val.py. One process, one core
(Modular-True and the expert's replay: about 2 minutes for 14 houses).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from eqa.evaluate.nav import episode_metrics
from eqa.rollout.episodes import HouseJob
from modular_common import one_spawn, parser, patched_worker, val_houses

BINS = ((0.0, 0.01), (0.01, 0.3), (0.3, 1.01))  # not in view, in view, large


def main() -> None:
    ap = parser(__doc__, "0:14")
    one_spawn(ap, "T10")
    ap.add_argument("--rows", default="ShortestPath+VQA,Modular-True")
    args = ap.parse_args()
    w = patched_worker(args)
    ds = w.dataset
    types = {q["id"]: q["type"] for qs in ds["questions"].values() for q in qs}
    rows = args.rows.split(",")
    got: dict[str, list] = {r: [] for r in rows}
    for hid in val_houses(ds, args.houses):
        qs = [q["id"] for q in ds["questions"].get(hid, [])]
        for e in w.run_house(HouseJob(hid, qs, [args.spawn], rows))[0]:
            got[e.row].append((e.visible, episode_metrics(e)["accuracy"], types[e.question]))
    for row, eps in got.items():
        share = np.array([v for v, _, _ in eps], float)
        right = np.array([a for _, a, _ in eps], float)
        print(f"{row}, {args.spawn}, val houses {args.houses}: {len(eps)} episodes, accuracy "
              f"{right.mean() * 100:.1f}%, median share {np.nanmedian(share):.3f}")  # fmt: skip
        for lo, hi in BINS:
            cells = defaultdict(list)
            for v, a, t in eps:
                if lo <= v < hi:
                    cells[t].append(a)
            text = ", ".join(
                f"{t} {np.mean(a) * 100:.0f}% ({len(a)})" for t, a in sorted(cells.items())
            )
            print(f"  share {lo}-{min(hi, 1.0)}: {text}")


if __name__ == "__main__":
    main()
