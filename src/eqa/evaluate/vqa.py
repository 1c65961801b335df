"""``eqa eval vqa``: answering on expert (shortest-path) frames, the paper's ShortestPath+VQA row.

The VQA model sees the last 5 frames of each question's expert path; the blind model only the
question. Both are scored by the rank of the true answer among all answers (ties do not count
against it), with top-1 accuracy, MR and MRR, 95% bootstrap intervals and a per-type breakdown.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from eqa.data.cache import question_features
from eqa.data.format import load_dataset, question_table
from eqa.metrics import ranks, report
from eqa.models.checkpoint import SHIPPED, load_answerer
from eqa.models.vqa import predict_answers


def eval_vqa(data_dir, run_dir=None, split: str = "test", progress=None) -> dict[str, Any]:
    """Metrics of the VQA and blind models of ``run_dir`` (the shipped ones when None)."""
    run_dir = Path(run_dir) if run_dir is not None else SHIPPED
    dataset = load_dataset(data_dir)
    feats, ids, encoder_key = question_features(data_dir, dataset, run_dir / "cnn.pt", progress)
    table = question_table(dataset, ids)
    sel = np.arange(len(ids)) if split == "all" else np.flatnonzero(table["splits"] == split)
    if len(sel) == 0:
        raise ValueError(f"split {split!r} has no questions")
    truth = table["answers"][sel]
    types = [table["types"][i] for i in sel]
    out: dict[str, Any] = {"split": split, "checkpoints": str(run_dir)}
    for name in ("vqa", "blind"):
        model, ck = load_answerer(run_dir / f"{name}.pt", dataset, feats.shape[-1], kind=name)
        if ck["dataset"] != dataset["fingerprint"]:
            out.setdefault("warnings", []).append(
                f"{name}.pt was trained on dataset {ck['dataset']}, "
                f"this is {dataset['fingerprint']}"
            )
        if ck.get("encoder") != encoder_key:
            out.setdefault("warnings", []).append(
                f"{name}.pt was trained on features of another CNN than {run_dir}/cnn.pt"
            )
        scores = predict_answers(model, table["tokens"][sel], feats[sel])
        r = report(ranks(scores, truth), types)
        if name == "vqa":
            out.update(r)
        else:
            out["blind"] = r
    return out


def mean_and_spread(values: list[float]) -> dict[str, float]:
    """Mean and standard deviation over training seeds."""
    v = np.asarray(values, dtype=float)
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
        "seeds": len(v),
    }
