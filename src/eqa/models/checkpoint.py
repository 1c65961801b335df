"""Checkpoints: saving and loading them, and building the models they hold.

A checkpoint is one ``torch.save`` file of plain values only: the weights (``model``), the
training ``config`` (a plain dict), fingerprints of what it was trained on (``dataset``,
``encoder``), ``kind`` (what it is: "cnn", "vqa", "blind", "nav:MODEL") and, for the finished
models, the sizes needed to rebuild them (``feature_dim``, ``vocab_size``). Files are read with
``torch.load(weights_only=True)``: a file that holds anything but tensors and plain values
(a pickle that could run code) is refused, never executed. The loaders build the right module,
refuse a checkpoint of another kind than the one asked for (naming both) and one that does not fit
the dataset it is used with. ``SHIPPED`` is the folder of the checkpoints that come with the
package (the ``cpu`` preset).
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from torch import nn

from eqa.fileio import atomic_write_bytes
from eqa.house.catalog import SEMANTIC_NAMES
from eqa.models.cnn import Encoder
from eqa.models.nav import MODELS, make_navigator
from eqa.models.perception import PerceptionNet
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


class CheckpointError(ValueError):
    """A checkpoint file is unreadable, unsafe, of another kind, or does not fit its use."""


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint (weights and plain values only), with a clear error for a bad file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no checkpoint here; train one with `eqa train ...`")
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder, not a checkpoint file")
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        raise CheckpointError(f"{path}: cannot be read ({e.strerror})") from None
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        lines = [ln.strip() for ln in str(e).splitlines() if "GLOBAL" in ln.upper()]
        if not lines:
            raise CheckpointError(
                f"{path}: not a readable checkpoint (corrupt, truncated or not a torch file); "
                "retrain it"
            ) from None
        raise CheckpointError(
            f"{path}: refused: it holds more than weights and plain values ({lines[0][:160]}); "
            "eqa loads weights only and never runs code from a checkpoint. Retrain it with "
            "`eqa train ...`"
        ) from None
    except Exception:
        raise CheckpointError(
            f"{path}: not a readable checkpoint (corrupt, truncated or not a torch file); "
            "retrain it"
        ) from None
    if not isinstance(ck, dict) or not isinstance(ck.get("model"), dict):
        raise CheckpointError(f"{path}: not an eqa checkpoint (no weights in it); retrain it")
    if not isinstance(ck.get("config"), dict):
        raise CheckpointError(f"{path}: not an eqa checkpoint (no config in it); retrain it")
    return ck


def checkpoint_kind(ck: Mapping[str, Any]) -> str:
    """What a checkpoint holds: "cnn", "vqa", "blind" or "nav:MODEL" (MODEL: "pacman-rl", ...).

    Checkpoints written before ``kind`` existed say it through their config.
    """
    if isinstance(ck.get("kind"), str):
        return ck["kind"]
    cfg = ck.get("config", {})
    model = cfg.get("model")
    if model in ANSWERERS:
        return str(model)
    if model in MODELS:
        return f"nav:{model}-rl" if "rl" in cfg else f"nav:{model}"
    if "train_frames" in cfg:
        return "cnn"
    return "unknown"


def _expect(path, ck: Mapping[str, Any], wanted: tuple[str, ...]) -> str:
    kind = checkpoint_kind(ck)
    if kind not in wanted:
        raise CheckpointError(
            f"{path}: is a {kind} checkpoint, but a {' or '.join(wanted)} checkpoint is needed "
            "here; point to the right file"
        )
    return kind


def _load_state(path, model: nn.Module, state: Mapping[str, Any], how: str) -> None:
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, KeyError) as e:
        first = str(e).strip().splitlines()[0]
        raise CheckpointError(
            f"{path}: its weights do not fit this model or dataset ({first[:200]}); "
            f"retrain with `{how}`"
        ) from None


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
    _expect(cnn_ckpt, ck, ("cnn",))
    enc = Encoder()
    state = {k[len("encoder.") :]: v for k, v in ck["model"].items() if k.startswith("encoder.")}
    _load_state(cnn_ckpt, enc, state, "eqa train cnn")
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, ck


def load_weights(model: nn.Module, path, kind: str, how: str) -> None:
    """Load checkpoint ``path``'s weights into ``model``, to fine-tune them.

    A checkpoint of another ``kind`` or shape is refused, naming ``how`` makes a right one.
    """
    ck = load_checkpoint(path)
    _expect(path, ck, (kind,))
    _load_state(path, model, ck["model"], how)


def perception_arch(config: Mapping[str, Any]) -> dict[str, Any]:
    """:class:`PerceptionNet`'s keyword arguments from a training config (a dict).

    Older checkpoints lack the later fields, which then take the network's defaults.
    """
    arch: dict[str, Any] = {}
    if config.get("context"):
        arch["context"] = True
    if config.get("stages"):
        arch["stages"] = tuple(config["stages"])
    if config.get("decoder_width"):
        arch["width"] = int(config["decoder_width"])
    if config.get("bf16"):
        arch["bf16"] = True
    return arch


def load_perception(path) -> PerceptionNet:
    """The modular navigator's trained perception network, frozen, in eval mode."""
    ck = load_checkpoint(path)
    _expect(path, ck, ("perception",))
    model = PerceptionNet(len(SEMANTIC_NAMES), **perception_arch(ck.get("config") or {}))
    _load_state(path, model, ck["model"], "eqa train perception")
    # Channels-last weights (torch's stubs lack the keyword): what oneDNN's bfloat16 kernels
    # are fast in; a float32 network's outputs are unchanged to the bit.
    model.eval().to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    for p in model.parameters():
        p.requires_grad_(False)
    return model


def make_answerer(
    kind: str, n_questions: int, n_answers: int, feature_dim: int, hidden: int = 128
) -> nn.Module:
    """A fresh VQA (question + last 5 frames) or blind (question only) model."""
    if kind == "blind":
        return BlindModel(n_questions, n_answers, hidden=hidden)
    if kind == "vqa":
        return VQAModel(n_questions, n_answers, feature_dim, hidden=hidden)
    raise ValueError(f"model must be one of {', '.join(ANSWERERS)}, got {kind!r}")


def load_answerer(
    path, dataset: Mapping[str, Any], feature_dim: int, kind: str | None = None
) -> tuple[nn.Module, dict]:
    """A trained VQA or blind model (``kind`` when given); refuses one that does not fit."""
    ck = load_checkpoint(path)
    _expect(path, ck, (kind,) if kind else ANSWERERS)
    cfg = ck["config"]
    model = make_answerer(
        cfg["model"],
        len(dataset["vocab"]["questions"]),
        len(dataset["vocab"]["answers"]),
        feature_dim,
        hidden=cfg.get("hidden", 128),
    )
    _load_state(path, model, ck["model"], "eqa train vqa")
    model.eval()
    return model, ck


def load_navigator(
    path, dataset: Mapping[str, Any] | None = None, kind: str | None = None
) -> tuple[nn.Module, dict]:
    """A trained navigator and its checkpoint; refuses one that does not fit ``dataset``.

    ``kind``: the navigator expected, "pacman" or "pacman-rl" say; another one is refused.
    """
    ck = load_checkpoint(path)
    if kind is not None:
        _expect(path, ck, (f"nav:{kind}",))
    elif not checkpoint_kind(ck).startswith("nav:"):
        _expect(path, ck, tuple(f"nav:{m}" for m in MODELS))
    for key in ("feature_dim", "vocab_size"):
        if not isinstance(ck.get(key), int):
            raise CheckpointError(f"{path}: lacks '{key}'; retrain with `eqa train nav`")
    model = make_navigator(ck["config"]["model"], ck["feature_dim"], ck["vocab_size"])
    if dataset is not None and ck["vocab_size"] != len(dataset["vocab"]["questions"]):
        raise CheckpointError(
            f"{path}: trained on a question vocabulary of {ck['vocab_size']} tokens, this "
            f"dataset has {len(dataset['vocab']['questions'])}; retrain with `eqa train nav`"
        )
    _load_state(path, model, ck["model"], "eqa train nav")
    model.eval()
    return model, ck
