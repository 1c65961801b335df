"""Pieces every trainer shares: presets, resuming a run, seeding, logging."""

from __future__ import annotations

import os
import tomllib
from dataclasses import MISSING, asdict, fields
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from eqa.models.checkpoint import load_checkpoint, save_checkpoint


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
    """A config dataclass from a preset, with non-None ``overrides`` applied.

    A TOML list becomes a tuple, as the same setting given on the command line is.
    """
    preset_values = train_preset(preset, stage)
    values = {"preset": preset}
    values.update({k: tuple(v) if isinstance(v, list) else v for k, v in preset_values.items()})
    names = {f.name for f in fields(cls)}
    values.update({k: v for k, v in overrides.items() if v is not None and k in names})
    return cls(**values)


def same_run(saved: dict, cfg) -> bool:
    """True when a saved config describes the same run as ``cfg`` but for its length.

    A run asked for more epochs (or RL iterations) than it had resumes from where it stopped;
    not a run with a cosine learning rate, whose schedule spans its whole length.
    """
    now = asdict(cfg)
    # A field added since the run was saved takes its default there (the run predates it).
    defaults = {f.name: f.default for f in fields(cfg) if f.default is not MISSING}
    saved = {**{k: v for k, v in defaults.items() if k not in saved}, **saved}
    length = ("iterations", "rounds") if now.get("cosine") else ("epochs", "iterations", "rounds")
    return {k: v for k, v in saved.items() if k not in length} == {
        k: v for k, v in now.items() if k not in length
    }


def resume(
    path: str | os.PathLike,
    cfg,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    generator: torch.Generator | None = None,
    **fingerprints: str,
) -> dict[str, Any] | None:
    """Restore a run's last state from ``path`` when it is the same run; else None.

    The same run: the saved config equals ``cfg`` but for its length (:func:`same_run`) and every
    fingerprint (``dataset=...``, ``encoder=...``) matches. Then the model's, the optimiser's and
    the generator's states are restored and the whole checkpoint is returned (for the trainer's
    own fields, such as the epoch).
    """
    if not Path(path).exists():
        return None
    ck = load_checkpoint(path)
    if not same_run(ck["config"], cfg) or any(ck.get(k) != v for k, v in fingerprints.items()):
        return None
    model.load_state_dict(ck["model"])
    optimizer.load_state_dict(ck["optimizer"])
    if generator is not None:
        generator.set_state(ck["generator"])
    return ck


def save_last(
    path: str | os.PathLike,
    cfg,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    generator: torch.Generator | None = None,
    **values: Any,
) -> None:
    """Save a run's state for :func:`resume`: weights, optimiser, generator, config, ``values``."""
    extra = {"generator": generator.get_state()} if generator is not None else {}
    save_checkpoint(
        path, model=model.state_dict(), optimizer=optimizer.state_dict(), config=cfg,
        **extra, **values,
    )  # fmt: skip


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch for this run (deterministic CPU kernels) and return a generator for data."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    g = torch.Generator()
    g.manual_seed(seed)
    return g


class Logger:
    """TensorBoard scalars when tensorboard is installed, always a plain-text log beside them.

    With ``config`` (the stage's config dataclass) the run's hyperparameters are written for
    TensorBoard's HParams tab (beside ``metrics``, the tags it tabulates) and as text; use
    :meth:`epoch` to put a stage's train and val numbers at the same step.
    """

    def __init__(
        self, folder: str | os.PathLike, config: Any = None, metrics: tuple = (), active=True
    ):
        """Log into ``folder`` (created); ``active=False`` logs nothing (torchrun ranks > 0)."""
        self.active = active
        if not active:
            return
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(self.folder))
        except ImportError:
            self.tb = None
        self.text = open(self.folder / "log.txt", "a")  # noqa: SIM115 - closed in close()
        if config is not None:
            self._config(config, metrics)

    def _config(self, config: Any, metrics: tuple) -> None:
        import json

        params = asdict(config) if hasattr(config, "__dataclass_fields__") else dict(config)
        flat = {k: v if isinstance(v, bool | int | float | str) else json.dumps(v)
                for k, v in params.items()}  # fmt: skip
        self.text.write(f"config\t{json.dumps(params, sort_keys=True)}\n")
        if self.tb is None:
            return
        from torch.utils.tensorboard.summary import hparams

        # Written into this run's own event file (SummaryWriter.add_hparams would start a new,
        # time-named run folder): HParams reads the metrics from the scalars with these tags.
        for summary in hparams(flat, {m: 0.0 for m in metrics}):
            self.tb.file_writer.add_summary(summary)
        block = "\n".join(f"    {k} = {v}" for k, v in sorted(flat.items()))
        self.tb.add_text("config", block, 0)

    def scalar(self, tag: str, value: float, step: int) -> None:
        """Record ``tag`` = ``value`` at ``step``."""
        if not self.active:
            return
        if self.tb is not None:
            self.tb.add_scalar(tag, value, step)
        self.text.write(f"{step}\t{tag}\t{value:.6g}\n")
        self.text.flush()

    def epoch(self, step: int, train: dict[str, float], val: dict[str, float]) -> None:
        """An epoch's train means as ``train/*`` and its val numbers as ``val/*``, at ``step``."""
        for split, values in (("train", train), ("val", val)):
            for k, v in values.items():
                self.scalar(f"{split}/{k}", float(v), step)

    def close(self) -> None:
        """Flush and close."""
        if not self.active:
            return
        if self.tb is not None:
            self.tb.close()
        self.text.close()


def require_in_run(run_dir: Path, *needs: tuple[str, str]) -> None:
    """Refuse to start before earlier stages: each (file in ``run_dir``, command that makes it).

    Raises:
        FileNotFoundError: naming the first missing file and the command to run.
    """
    for name, how in needs:
        if not (run_dir / name).exists():
            raise FileNotFoundError(f"{run_dir / name}: missing; run `{how} --run {run_dir}` first")
