"""One row of several seeds' tables: mean and spread over seeds, each seed's 95% interval.

Usage (what README's seed lines quote):

    .venv/bin/python bench/seeds_summary.py --row Modular-CNN results/cpu/table.json \
        results/cpu-perception-seed1/table.json results/cpu-perception-seed2/table.json

Per spawn: accuracy, d_T, %stop and %vis as mean +- standard deviation over the tables (ddof 1),
then each table's value and its bootstrap 95% interval (``ci95`` of ``eqa eval nav``). With
``--paired Forward-only`` (a row of every table), also each table's paired accuracy difference
to that row, question by question, with its 95% interval (``paired`` of ``eqa eval nav``), and
their mean over the tables.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

COLUMNS = (("accuracy", True), ("d_T", False), ("stop", True), ("visible", True))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--row", required=True)
    ap.add_argument("--paired", default=None, help="a baseline row: the paired accuracy lead")
    ap.add_argument("tables", nargs="+", help="table.json of each seed")
    args = ap.parse_args()
    cells = []
    for path in args.tables:
        rows = json.load(open(path))["rows"]
        if args.row not in rows:
            raise SystemExit(f"{path}: has no row {args.row!r} (it has {', '.join(rows)})")
        cells.append(rows[args.row])
    print(f"{args.row}, {len(cells)} seeds")
    for sp in ("T10", "T30", "T50"):
        parts = []
        for key, pct in COLUMNS:
            v = np.array([c[sp][key] for c in cells]) * (100 if pct else 1)
            sd = v.std(ddof=1) if len(v) > 1 else float("nan")
            parts.append(f"{key} {v.mean():.{1 if pct else 2}f} +- {sd:.{1 if pct else 2}f}")
        print(f"  T-{sp[1:]}: " + ", ".join(parts))
        leads = []
        for path, c in zip(args.tables, cells, strict=True):
            lo, hi = c[sp]["ci95"]["accuracy"]
            line = f"    {c[sp]['accuracy'] * 100:.1f}% ({lo * 100:.1f}-{hi * 100:.1f})"
            if args.paired:
                pair = c[sp].get("paired", {}).get(args.paired)
                if pair is None:
                    raise SystemExit(f"{path}: {args.row} {sp} has no paired {args.paired!r}")
                leads.append(100 * pair["accuracy"])
                plo, phi = (100 * x for x in pair["ci95"]["accuracy"])
                line += f", {leads[-1]:+.1f} ({plo:+.1f} to {phi:+.1f}) vs {args.paired}"
            print(f"{line}  {path}")
        if leads:
            sd = np.std(leads, ddof=1) if len(leads) > 1 else float("nan")
            print(f"    paired vs {args.paired}: {np.mean(leads):+.1f} +- {sd:.1f}")


if __name__ == "__main__":
    main()
