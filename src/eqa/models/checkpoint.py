"""Checkpoints: saving and loading them, and building the models they hold.

A checkpoint is one ``torch.save`` file: the weights (``model``), the training ``config`` (a
plain dict), fingerprints of what it was trained on (``dataset``, ``encoder``) and, for the
finished models, the sizes needed to rebuild them (``feature_dim``, ``vocab_size``). The
loaders here build the right module from a checkpoint and refuse one that does not fit the
dataset it is used with. ``SHIPPED`` is the folder of the checkpoints that come with the package
(the ``cpu`` preset).
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from torch import nn

from eqa.fileio import atomic_write_bytes
from eqa.models.cnn import Encoder
from eqa.models.nav import make_navigator
from eqa.models.vqa import BlindModel, VQAModel

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints" / "cpu"
ANSWERERS = ("vqa", "blind")


def save_checkpoint(path: str | os.PathLike, **payload: Any) -> None:
    """Write a checkpoint atomically (configs are stored as plain dicts)."""
    payload = {
        k: asdict(v) if hasattr(v, "__dataclass_fields__") else v for k, v in payload.items()
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint, with a clear error when it is missing or corrupt."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no checkpoint here; train one with `eqa train ...`")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:
        raise ValueError(f"{path}: not a readable checkpoint ({e}); retrain it") from None


def state_fingerprint(state_dict: dict[str, torch.Tensor]) -> str:
    """Short hash of a model's weights (what a feature cache was computed with)."""
    h = hashlib.sha256()
    for k in sorted(state_dict):
        h.update(k.encode())
        h.update(state_dict[k].detach().cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def load_encoder(cnn_ckpt) -> tuple[Encoder, dict]:
    """The frozen encoder of a pretrained multitask CNN checkpoint, and the checkpoint."""
    ck = load_checkpoint(cnn_ckpt)
    enc = Encoder()
    enc.load_state_dict(
        {k[len("encoder.") :]: v for k, v in ck["model"].items() if k.startswith("encoder.")}
    )
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, ck


def make_answerer(
    kind: str, n_questions: int, n_answers: int, feature_dim: int, hidden: int = 128
) -> nn.Module:
    """A fresh VQA (question + last 5 frames) or blind (question only) model."""
    if kind == "blind":
        return BlindModel(n_questions, n_answers, hidden=hidden)
    if kind == "vqa":
        return VQAModel(n_questions, n_answers, feature_dim, hidden=hidden)
    raise ValueError(f"model must be one of {', '.join(ANSWERERS)}, got {kind!r}")


def load_answerer(path, dataset: Mapping[str, Any], feature_dim: int) -> tuple[nn.Module, dict]:
    """A trained VQA or blind model; refuses one trained on another dataset version's vocab."""
    ck = load_checkpoint(path)
    cfg = ck["config"]
    model = make_answerer(
        cfg["model"],
        len(dataset["vocab"]["questions"]),
        len(dataset["vocab"]["answers"]),
        feature_dim,
        hidden=cfg.get("hidden", 128),
    )
    try:
        model.load_state_dict(ck["model"])
    except RuntimeError as e:
        raise ValueError(
            f"{path}: does not fit this dataset's vocabularies or features ({e}); "
            "retrain with `eqa train vqa`"
        ) from None
    model.eval()
    return model, ck


def load_navigator(path, dataset: Mapping[str, Any] | None = None) -> tuple[nn.Module, dict]:
    """A trained navigator and its checkpoint; refuses one that does not fit ``dataset``."""
    ck = load_checkpoint(path)
    model = make_navigator(ck["config"]["model"], ck["feature_dim"], ck["vocab_size"])
    if dataset is not None and ck["vocab_size"] != len(dataset["vocab"]["questions"]):
        raise ValueError(
            f"{path}: trained on a question vocabulary of {ck['vocab_size']} tokens, this "
            f"dataset has {len(dataset['vocab']['questions'])}; retrain with `eqa train nav`"
        )
    model.load_state_dict(ck["model"])
    model.eval()
    return model, ck
