"""Answering metrics: rank of the true answer, MR, MRR, top-1 accuracy, bootstrap intervals.

Used by training (model selection on val) and evaluation (the tables); pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def ranks(scores: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rank of the true answer per question: 1 + the number of answers scored strictly higher.

    Ties do not push the truth down (REFERENCE.md, "Metrics"): with all scores equal every
    answer has rank 1.

    Args:
        scores: (N, A) answer scores.
        truth: (N,) index of the true answer.
    """
    true_score = scores[np.arange(len(truth)), truth]  # (N,)
    return 1 + (scores > true_score[:, None]).sum(axis=1)


def answer_metrics(r: np.ndarray) -> dict[str, float]:
    """Accuracy (rank 1 with no higher score), mean rank and mean reciprocal rank."""
    if len(r) == 0:
        return {"accuracy": float("nan"), "mean_rank": float("nan"), "mrr": float("nan")}
    return {
        "accuracy": float((r == 1).mean()),
        "mean_rank": float(r.mean()),
        "mrr": float((1.0 / r).mean()),
    }


def bootstrap_ci(
    values: np.ndarray, stat=np.mean, n: int = 1000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``stat`` over resampled questions."""
    if len(values) == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    idx = rng.integers(len(values), size=(n, len(values)))
    stats = np.array([stat(values[i]) for i in idx])
    lo, hi = np.percentile(stats, [100 * (1 - level) / 2, 100 * (1 + level) / 2])
    return float(lo), float(hi)


def report(r: np.ndarray, types: Sequence[str]) -> dict:
    """Metrics overall with 95% intervals, and per question type."""
    out = answer_metrics(r)
    out["accuracy_ci95"] = bootstrap_ci((r == 1).astype(float))
    out["mean_rank_ci95"] = bootstrap_ci(r.astype(float))
    names = sorted({str(t) for t in types})
    types = np.asarray(types)
    out["by_type"] = {t: float((r[types == t] == 1).mean()) for t in names}
    out["mean_rank_by_type"] = {t: float(r[types == t].mean()) for t in names}
    out["questions"] = int(len(r))
    return out
