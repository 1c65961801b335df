"""Embodied Question Answering on procedurally generated, license-free houses.

The public API (each loads its module on first use, so ``import eqa`` stays instant)::

    eqa.load_house(path)      # a house JSON -> eqa.house.model.House
    eqa.load_dataset(folder)  # dataset.json, validated -> dict (docs/FORMATS.md)
    eqa.make_env(data=folder, split="val", spawn="T30")  # gym.make("eqa/EmbodiedQA-v0", ...)
"""

from __future__ import annotations

from typing import Any

__all__ = ["__version__", "load_dataset", "load_house", "make_env"]

_LAZY = {
    "load_house": "eqa.house.model",
    "load_dataset": "eqa.data.format",
    "make_env": "eqa.env",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eqa")
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        return "0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        v = _version()
        globals()["__version__"] = v
        return v
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'eqa' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
