"""The dataset build configuration and its presets (``eqa/configs/datasets.toml``)."""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import asdict, dataclass, replace
from importlib import resources

from eqa.house.grid import TARGET_MARGIN
from eqa.questions.engine import PRESET_TYPES

BUILD_VERSION = 3  # bump when the build's code changes what it writes
# 2: preposition views; 3: target margin, best views inside the target region, final entropy filter


@dataclass(frozen=True)
class DatasetConfig:
    """Everything that decides a dataset build; the same config and seed give the same bytes."""

    preset: str
    """Name of the preset this config came from."""
    houses: int
    """Number of houses generated (house i of the seed never changes)."""
    splits: tuple[int, int, int]
    """Houses in train / val / test; disjoint, in this order over a seeded shuffle."""
    types: str
    """Question types: "eqa-v1" (location, color, color_room, preposition) or "eqa-full"."""
    seed: int = 0
    """Seed of houses, question sampling and expert sources."""
    max_per_type: int = 3
    """At most this many questions of each type per house (drawn after the entropy filter)."""
    min_path: int = 50
    """Drop questions whose expert path has fewer actions (stop included)."""
    source_percentile: float = 90.0
    """Sources are drawn among states at least this percentile of geodesic distance away."""
    min_entropy: float = 0.5
    """Entropy filter: minimum normalised entropy of a question string's answers."""
    min_count: int = 4
    """Entropy filter: minimum number of times a question string occurs."""
    target_margin: float = TARGET_MARGIN
    """Target region: free cells of the object's room within this distance of its box (m). The
    best view is chosen inside it, so the expert ends at distance 0; d_T, d_min and the RL and env
    rewards measure to it."""

    @property
    def question_types(self) -> tuple[str, ...]:
        """The question types of ``types``."""
        return PRESET_TYPES[self.types]

    def fingerprint(self) -> str:
        """Short hash of the config and build version: other caches are not reused."""
        text = json.dumps({**asdict(self), "build": BUILD_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def presets() -> dict[str, dict]:
    """The shipped presets, by name."""
    text = resources.files("eqa.configs").joinpath("datasets.toml").read_text()
    return tomllib.loads(text)


def load_config(
    preset: str, seed: int = 0, houses: int | None = None, target_margin: float | None = None
) -> DatasetConfig:
    """The config of ``preset``, with ``seed`` and optionally another house count or margin.

    With ``houses``, the splits keep the preset's proportions (each split at least one house).

    Raises:
        ValueError: for an unknown preset or too few houses.
    """
    all_presets = presets()
    if preset not in all_presets:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(all_presets)}")
    p = dict(all_presets[preset])
    cfg = DatasetConfig(preset=preset, seed=seed, **{**p, "splits": tuple(p["splits"])})
    if houses is not None:
        if houses < 3:
            raise ValueError(f"--houses must be at least 3 (one per split), got {houses}")
        total = sum(cfg.splits)
        val = max(1, round(houses * cfg.splits[1] / total))
        test = max(1, round(houses * cfg.splits[2] / total))
        cfg = replace(cfg, houses=houses, splits=(houses - val - test, val, test))
    if target_margin is not None:
        if not 0.0 < target_margin <= 5.0:
            raise ValueError(f"--target-margin must be in (0, 5] metres, got {target_margin}")
        cfg = replace(cfg, target_margin=float(target_margin))
    if sum(cfg.splits) != cfg.houses:
        raise ValueError(f"preset {preset}: splits {cfg.splits} do not add up to {cfg.houses}")
    return cfg
