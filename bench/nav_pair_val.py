"""Two checkpoints of one learned navigator, paired on the val split: which one is better?

    python bench/nav_pair_val.py --kind lstm-q-ppo A.pt B.pt [--houses 0:67] [--nav-vqa V.pt]

Both navigators (and Forward-only) run every val question from T-10 / T-30 / T-50 in the same
lockstep jobs as ``eqa eval nav`` (greedy, the shipped CNN and VQA), on both cores. Prints,
per spawn, accuracy, d_T, %stop and %r_T (ending in the target's room) of each, and B minus A
question by question with a 95% bootstrap interval: the comparison the table's ``paired`` makes
against the baselines, here between two candidates, so that a change is judged on val before
it is shipped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eqa.data.format import load_dataset  # noqa: E402
from eqa.evaluate.nav import PAIRED_METRICS, SPAWNS, paired_difference  # noqa: E402
from eqa.models.checkpoint import SHIPPED  # noqa: E402
from modular_common import paired_options, row_metrics, summary_line, val_houses  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--kind", required=True, help="the checkpoints' navigator, e.g. lstm-q-ppo")
    paired_options(ap)
    args = ap.parse_args()
    ds = load_dataset(args.data)
    houses = val_houses(ds, args.houses)
    rows = {"A": args.a, "B": args.b}
    worker = {
        "data_dir": args.data, "cnn_ckpt": str(SHIPPED / "cnn.pt"),
        "vqa_ckpt": str(SHIPPED / "vqa.pt"), "navigators": rows,
        "kinds": {r: args.kind for r in rows}, "nav_vqa_ckpt": args.nav_vqa,
    }  # fmt: skip
    per = row_metrics(ds, houses, worker, list(rows), args.workers)
    print(f"{len(houses)} val houses; A = {args.a}, B = {args.b}")
    for sp in SPAWNS:
        a, b, f = per[("A", sp)], per[("B", sp)], per[("Forward-only", sp)]
        line = [sp]
        for name, m in (("A", a), ("B", b), ("Forward-only", f)):
            line.append(summary_line(name, m.values(), keys=("stop", "r_T")))
        diff = paired_difference(b, a)
        for k in PAIRED_METRICS:  # accuracy in points, d_T in metres
            scale = 100 if k == "accuracy" else 1
            lo, hi = (scale * x for x in diff["ci95"][k])
            line.append(f"B-A {k} {scale * diff[k]:+.2f} ({lo:+.2f} to {hi:+.2f})")
        print(" | ".join(line), flush=True)


if __name__ == "__main__":
    main()
