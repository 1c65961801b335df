"""Pieces every trainer shares: presets, checkpoints (config + dataset fingerprint), logging."""

from __future__ import annotations

import hashlib
import io
import os
import tomllib
from dataclasses import asdict, fields
from importlib import resources
from pathlib import Path
from typing import Any

import torch


def train_preset(preset: str, stage: str) -> dict[str, Any]:
    """The ``[preset.stage]`` table of ``eqa/configs/train.toml``.

    Raises:
        ValueError: naming the presets that exist.
    """
    text = resources.files("eqa.configs").joinpath("train.toml").read_text()
    table = tomllib.loads(text)
    if preset not in table or stage not in table[preset]:
        have = ", ".join(k for k, v in table.items() if stage in v)
        raise ValueError(f"no {stage} preset {preset!r}; choose one of {have}")
    return dict(table[preset][stage])


def make_config(cls, preset: str, stage: str, **overrides):
    """A config dataclass from a preset, with non-None ``overrides`` applied."""
    values = {"preset": preset, **train_preset(preset, stage)}
    names = {f.name for f in fields(cls)}
    values.update({k: v for k, v in overrides.items() if v is not None and k in names})
    return cls(**values)


def same_run(saved: dict, cfg) -> bool:
    """True when a saved config describes the same run as ``cfg`` but for its length.

    A run asked for more epochs (or RL iterations) than it had resumes from where it stopped.
    """
    length = ("epochs", "iterations")
    now = asdict(cfg)
    return {k: v for k, v in saved.items() if k not in length} == {
        k: v for k, v in now.items() if k not in length
    }


def save_checkpoint(path: str | os.PathLike, **payload: Any) -> None:
    """Write a checkpoint atomically (configs are stored as plain dicts)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        k: asdict(v) if hasattr(v, "__dataclass_fields__") else v for k, v in payload.items()
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)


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


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch for this run (deterministic CPU kernels) and return a generator for data."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    g = torch.Generator()
    g.manual_seed(seed)
    return g


class Logger:
    """TensorBoard scalars when tensorboard is installed, always a plain-text log beside them."""

    def __init__(self, folder: str | os.PathLike):
        """Log into ``folder`` (created)."""
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(self.folder))
        except ImportError:
            self.tb = None
        self.text = open(self.folder / "log.txt", "a")  # noqa: SIM115 - closed in close()

    def scalar(self, tag: str, value: float, step: int) -> None:
        """Record ``tag`` = ``value`` at ``step``."""
        if self.tb is not None:
            self.tb.add_scalar(tag, value, step)
        self.text.write(f"{step}\t{tag}\t{value:.6g}\n")
        self.text.flush()

    def close(self) -> None:
        """Flush and close."""
        if self.tb is not None:
            self.tb.close()
        self.text.close()
