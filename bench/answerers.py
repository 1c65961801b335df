"""The README's answerer table: every row's accuracy answered by the paper's VQA and by vqa-nav.

Usage: .venv/bin/python bench/answerers.py PAPER.json NAV.json, as in
    .venv/bin/python bench/answerers.py results/cpu/table.json results/cpu-nav-answerer/table.json

The first table is ``eqa eval nav`` (one VQA for every row), the second the same episodes with
``--nav-answerer`` (ShortestPath+VQA keeps the paper's VQA in both). Prints one markdown row per
navigator: accuracy T-10 / T-30 / T-50 with each, the change, and the gap to Forward-only, to
Question-only (the question-only model, which keeps its answers in both; where the tables have
it) and to ShortestPath+VQA with the nav answerer.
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
    blind = _accs(nav["Question-only"]) if "Question-only" in nav else None
    head = ["row", "paper VQA", "vqa-nav", "change", "vs Forward-only"]
    head += ["vs Question-only"] * (blind is not None) + ["vs ShortestPath+VQA"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row, cells in nav.items():
        if row not in paper or row in ("ShortestPath+VQA", "Question-only"):
            continue
        a, b = _accs(paper[row]), _accs(cells)
        vs = [_diff(fwd, b)] + ([_diff(blind, b)] if blind is not None else []) + [_diff(oracle, b)]
        cols = [row, _join(a), _join(b), _join(_diff(a, b), True)]
        print("| " + " | ".join(cols + [_join(v, True) for v in vs]) + " |")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__.splitlines()[2])
    main(sys.argv[1], sys.argv[2])
