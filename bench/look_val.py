"""A navigator alone and with what it does after it stops (``+Look``, ``+Search``), on val.

    python bench/look_val.py [--row LSTM+Q-PPO] [--then +Look] [--houses 0:67] [--nav-vqa V.pt]
        [--colour-answerer] [--save RUN.json] [--against EARLIER.json]

The row's shipped navigator, the same navigator wrapped in :class:`eqa.rollout.look.LookAgent`
(``--then +Look``; with ``+Search`` a fruitless sweep hands over to the modular navigator), and
Forward-only run every val question from T-10 / T-30 / T-50 in the same lockstep jobs as
``eqa eval nav`` (greedy, the shipped CNN and VQA, or ``--nav-vqa``; with
``--colour-answerer`` colour questions are answered as ``eqa eval nav --colour-answerer`` does),
on both cores. Prints, per spawn, accuracy, d_T, %stop, %vis, %r_T and actions of each, and the
wrapped row minus the row, question by question, with a 95% bootstrap interval. ``--save``
keeps every episode's metrics; ``--against`` a saved run (the same houses, another
``--nav-vqa`` or ``--then``) also prints the wrapped row's difference to that run's wrapped row,
question by question.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eqa.data.format import load_dataset  # noqa: E402
from eqa.evaluate.nav import LEARNED, SPAWNS, paired_difference  # noqa: E402
from eqa.fileio import atomic_write_text  # noqa: E402
from eqa.models.checkpoint import SHIPPED  # noqa: E402
from eqa.rollout.look import LOOK_SUFFIX, SEARCH_SUFFIX, base_row  # noqa: E402
from modular_common import paired_options, row_metrics, summary_line, val_houses  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    navigators = [r for r in LEARNED if base_row(r) == r]  # not the look rows
    ap.add_argument("--row", default="LSTM+Q-PPO", choices=navigators)
    ap.add_argument("--then", default=LOOK_SUFFIX, choices=[LOOK_SUFFIX, SEARCH_SUFFIX])
    ap.add_argument("--ckpt", default=str(SHIPPED), help="folder of the networks")
    paired_options(ap)
    ap.add_argument(
        "--colour-answerer",
        action="store_true",
        help="answer colours off the object's pixels, as eqa eval nav does",
    )
    ap.add_argument("--save", default=None, help="write every episode's metrics to this JSON")
    ap.add_argument("--against", default=None,
                    help="a --save of an earlier run on the same houses (another --nav-vqa or "
                         "--then): the wrapped row's paired difference to it")  # fmt: skip
    args = ap.parse_args()
    ds = load_dataset(args.data)
    houses = val_houses(ds, args.houses)
    ck = Path(args.ckpt)
    look = args.row + args.then
    rows = {args.row: str(ck / LEARNED[args.row]), look: str(ck / LEARNED[args.row])}
    worker = {
        "data_dir": args.data, "cnn_ckpt": str(ck / "cnn.pt"), "vqa_ckpt": str(ck / "vqa.pt"),
        "navigators": rows, "nav_vqa_ckpt": args.nav_vqa, "colour_answer": args.colour_answerer,
    }  # fmt: skip
    earlier = json.loads(Path(args.against).read_text()) if args.against else None
    per = row_metrics(ds, houses, worker, list(rows), args.workers)
    if args.save:
        atomic_write_text(args.save, json.dumps({f"{r} {sp}": m for (r, sp), m in per.items()}))
    print(f"{len(houses)} val houses; {args.row} against {look}")
    for sp in SPAWNS:
        line = [sp]
        for name in (args.row, look, "Forward-only"):
            line.append(summary_line(name, per[(name, sp)].values()))
        diff = paired_difference(per[(look, sp)], per[(args.row, sp)])
        lo, hi = (100 * x for x in diff["ci95"]["accuracy"])
        line.append(f"{args.then} accuracy {100 * diff['accuracy']:+.1f} ({lo:+.1f} to {hi:+.1f})")
        lo, hi = diff["ci95"]["d_T"]
        line.append(f"d_T {diff['d_T']:+.2f} ({lo:+.2f} to {hi:+.2f}) m")
        if earlier is not None:
            # the earlier run's wrapped row (+Look or +Search) from the same spawn
            key = next(k for k in earlier if k.startswith(args.row + "+") and k.endswith(sp))
            diff = paired_difference(per[(look, sp)], earlier[key])
            lo, hi = (100 * x for x in diff["ci95"]["accuracy"])
            line.append(f"vs --against {100 * diff['accuracy']:+.1f} ({lo:+.1f} to {hi:+.1f})")
        print(" | ".join(line), flush=True)


if __name__ == "__main__":
    main()
