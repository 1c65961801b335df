"""Registers ``eqa/EmbodiedQA-v0`` as soon as ``gymnasium`` is imported.

Gymnasium 1.x no longer loads plugins from the ``gymnasium.envs`` entry point, so
``import gymnasium as gym; gym.make("eqa/EmbodiedQA-v0")`` would need an ``import eqa.env`` that
no convention asks for. The install puts ``eqa-gymnasium.pth`` in site-packages; it imports this
module at start-up, which only adds a finder to ``sys.meta_path`` (no gymnasium, numpy or torch
import). When ``gymnasium`` is first imported, the finder lets the real import run and then
registers the env by its entry-point string, so ``eqa.env`` itself loads only on ``gym.make``.
"""

from __future__ import annotations

import importlib.util
import sys
from typing import Any

ENV_ID = "eqa/EmbodiedQA-v0"
ENTRY_POINT = "eqa.env:EmbodiedQAEnv"


def register(gymnasium: Any) -> None:
    """Register the env in ``gymnasium``'s registry (once)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT)


class _GymnasiumFinder:
    """A one-shot meta-path finder: the real spec of ``gymnasium``, registering after it runs."""

    def find_spec(self, name: str, path: Any = None, target: Any = None):
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module: Any) -> None:
            run(module)
            try:
                register(module)
            except Exception as e:  # never break `import gymnasium` over the plugin
                print(f"eqa: could not register {ENV_ID} with gymnasium: {e}", file=sys.stderr)

        loader.exec_module = exec_module
        return spec


def install() -> None:
    """Register now if gymnasium is loaded, else when it is imported."""
    if "gymnasium" in sys.modules:
        register(sys.modules["gymnasium"])
    elif not any(isinstance(f, _GymnasiumFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymnasiumFinder())


install()
