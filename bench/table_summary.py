"""The README's "Reading the table" lines: per spawn, the best own-camera row against Forward-only
and, where the table has it, against Question-only (the question alone, no frame).

Usage: .venv/bin/python bench/table_summary.py results/cpu/table.json

"Own camera" leaves out the oracles (ShortestPath+VQA, Modular-True's simulator perception),
the blind baselines and HumanNav, as issue 15's "best navigator" does. Accuracy and d_T with the
95% bootstrap intervals of ``table.json``; "apart" when the intervals do not overlap; "paired"
(tables that have it): the difference from the baseline question by question and its 95%
interval, the sharper test of the same claim.
"""

from __future__ import annotations

import json
import sys

NOT_OWN_CAMERA = (
    "Forward-only", "Random", "Question-only", "ShortestPath+VQA", "Modular-True", "HumanNav"
)  # fmt: skip


def _cell(c: dict, key: str, pct: bool) -> tuple[str, float, float]:
    lo, hi = c["ci95"][key]

    def f(v: float) -> str:
        return f"{v * 100:.0f}" if pct else f"{v:.2f}"

    unit = "%" if pct else " m"
    return f"{f(c[key])}{unit} ({f(lo)}-{f(hi)})", lo, hi


def main(path: str) -> None:
    rows = json.load(open(path))["rows"]
    own = [r for r in rows if r not in NOT_OWN_CAMERA]
    for sp in ("T10", "T30", "T50"):
        fwd = rows["Forward-only"][sp]
        ba = max(own, key=lambda r: rows[r][sp]["accuracy"])
        bd = min(own, key=lambda r: rows[r][sp]["d_T"])
        a, alo, _ = _cell(rows[ba][sp], "accuracy", True)
        fa, _, fhi = _cell(fwd, "accuracy", True)
        d, _, dhi = _cell(rows[bd][sp], "d_T", False)
        fd, fdlo, _ = _cell(fwd, "d_T", False)
        blind = ""
        if "Question-only" in rows:
            qa, qlo, qhi = _cell(rows["Question-only"][sp], "accuracy", True)
            _, _, ahi = _cell(rows[ba][sp], "accuracy", True)
            side = "above" if alo > qhi else "below" if ahi < qlo else "overlap"
            blind = f", Question-only {qa} ({side}{_paired(rows[ba][sp], 'Question-only')})"
        print(
            f"  - T-{sp[1:]}: best accuracy {ba} {a} vs Forward-only {fa} (intervals "
            f"{'apart' if alo > fhi else 'overlap'}{_paired(rows[ba][sp], 'Forward-only')})"
            f"{blind}; lowest d_T {bd} {d} vs Forward-only {fd} "
            f"({'apart' if dhi < fdlo else 'overlap'}"
            f"{_paired(rows[bd][sp], 'Forward-only', 'd_T')})"
        )


def _paired(cell: dict, base: str, key: str = "accuracy") -> str:
    """ "; paired +x (lo to hi)": the cell's difference from ``base`` question by question."""
    p = cell.get("paired", {}).get(base)
    if p is None:
        return ""
    lo, hi = p["ci95"][key]
    scale, unit = (100, " points") if key == "accuracy" else (1, " m")
    return f"; paired {p[key] * scale:+.1f}{unit}, {lo * scale:+.1f} to {hi * scale:+.1f}"


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "results/cpu/table.json")
