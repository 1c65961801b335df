"""Does fusing in the question-only model's answers help a navigator more than walking forward?

Usage (from the repository root), on the files ``bench/answer_prior.py --save`` writes:

    .venv/bin/python bench/answer_prior.py --row LSTM+Q-PPO+Look --houses 0:27 \
        --nav-vqa src/eqa/checkpoints/cpu/vqa-nav.pt --save look.npz
    .venv/bin/python bench/answer_prior.py --row Forward-only --houses 0:27 \
        --nav-vqa src/eqa/checkpoints/cpu/vqa-nav.pt --save forward.npz
    .venv/bin/python bench/answer_fusion.py look.npz forward.npz

Per file, answerer (the paper's VQA, vqa-nav) and spawn, the accuracy of the product of
experts ``log p_answerer + lambda * log p_question-only`` for a few ``lambda`` (0: the answerer
alone), of the two models' mean, and of the question-only model alone; then the paper VQA's
and the question-only model's accuracy per question type. A fusion that lifts walking forward as
much as the navigator says nothing for navigation: compare the files' rows.
"""

from __future__ import annotations

import argparse

import numpy as np

from eqa.data.format import load_dataset

LAMBDAS = (0.0, 0.5, 1.0, 2.0, 4.0)


def softmax(x: np.ndarray) -> np.ndarray:
    """Row-wise softmax of scores (N, A)."""
    e = np.exp(x - x.max(1, keepdims=True))
    return e / e.sum(1, keepdims=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("saved", nargs="+", help=".npz files of bench/answer_prior.py --save")
    ap.add_argument("--data", default="data/eqa-v1")
    args = ap.parse_args()
    ds = load_dataset(args.data, check_houses=False)
    types = {q["id"]: q["type"] for qs in ds["questions"].values() for q in qs}
    for path in args.saved:
        d = np.load(path)
        truth, spawn = d["truth"], d["spawn"]
        kind = np.array([types[q] for q in d["question"]])
        blind = softmax(d["scores_blind"])
        alone = blind.argmax(1) == truth  # the question-only model right
        print(path, f"({len(truth)} episodes)")
        for name in ("vqa", "vqa-nav"):
            if f"scores_{name}" not in d:
                continue
            own = softmax(d[f"scores_{name}"])
            for sp in ("T10", "T30", "T50"):
                s = spawn == sp
                cells = []
                for lam in LAMBDAS:
                    fused = np.log(own + 1e-9) + lam * np.log(blind + 1e-9)
                    right = fused.argmax(1) == truth
                    cells.append(f"lambda {lam:g} {100 * right[s].mean():4.1f}")
                mean = (own + blind).argmax(1) == truth
                cells += [f"mean {100 * mean[s].mean():4.1f}",
                          f"question-only {100 * alone[s].mean():4.1f}"]  # fmt: skip
                print(f"  {name:7s} {sp}  " + "  ".join(cells))
        paper = d["scores_vqa"].argmax(1) == truth  # softmax keeps the argmax
        for sp in ("T10", "T30", "T50"):
            s = spawn == sp
            per = []
            for t in sorted(set(kind)):
                k = s & (kind == t)
                per.append(f"{t} {100 * paper[k].mean():.1f} / {100 * alone[k].mean():.1f}")
            print(f"  by type, paper VQA / question-only, {sp}: " + "; ".join(per))


if __name__ == "__main__":
    main()
