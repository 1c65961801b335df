"""The README's answerer table: every row's accuracy answered by the paper's VQA and by vqa-nav.

Usage: .venv/bin/python bench/answerers.py PAPER.json NAV.json, as in
    .venv/bin/python bench/answerers.py results/cpu/table.json results/cpu-nav-answerer/table.json

The first table is ``eqa eval nav`` (one VQA for every row), the second the same episodes with
``--nav-answerer`` (ShortestPath+VQA keeps the paper's VQA in both). Prints one markdown row per
navigator: accuracy T-10 / T-30 / T-50 with each, the change, and the gap to Forward-only and to
ShortestPath+VQA with the nav answerer.
"""

from __future__ import annotations

import json
import sys

SPAWNS = ("T10", "T30", "T50")


def _accs(cells: dict) -> list[float]:
    return [100 * cells[sp]["accuracy"] for sp in SPAWNS]


def _diff(a: list[float], b: list[float]) -> list[float]:
    return [y - x for x, y in zip(a, b, strict=True)]


def _join(values: list[float], signed: bool = False) -> str:
    return " / ".join(f"{v:+.1f}" if signed else f"{v:.1f}" for v in values)


def main(paper_path: str, nav_path: str) -> None:
    paper = json.load(open(paper_path))["rows"]
    nav = json.load(open(nav_path))["rows"]
    fwd, oracle = _accs(nav["Forward-only"]), _accs(nav["ShortestPath+VQA"])
    print("| row | paper VQA | vqa-nav | change | vs Forward-only | vs ShortestPath+VQA |")
    print("|---|---|---|---|---|---|")
    for row, cells in nav.items():
        if row not in paper or row == "ShortestPath+VQA":
            continue
        a, b = _accs(paper[row]), _accs(cells)
        print(
            f"| {row} | {_join(a)} | {_join(b)} | {_join(_diff(a, b), True)} "
            f"| {_join(_diff(fwd, b), True)} | {_join(_diff(oracle, b), True)} |"
        )


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__.splitlines()[2])
    main(sys.argv[1], sys.argv[2])
