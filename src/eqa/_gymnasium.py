"""Registers ``eqa/EmbodiedQA-v0`` as soon as ``gymnasium`` is imported.

Gymnasium 1.x no longer loads plugins from the ``gymnasium.envs`` entry point, so
``import gymnasium as gym; gym.make("eqa/EmbodiedQA-v0")`` would need an ``import eqa.env`` that
no convention asks for. The install puts ``eqa-gymnasium.pth`` in site-packages; it imports this
module at start-up, which only adds a finder to ``sys.meta_path`` (no gymnasium, numpy or torch
import). When ``gymnasium`` is imported, the finder hands the import system the real spec with
its loader wrapped: once the module has run, the env is registered by its entry-point string
(``eqa.env`` itself loads only on ``gym.make``) and the finder removes itself. A mere
``importlib.util.find_spec("gymnasium")`` (libraries probing for it) runs nothing and leaves the
finder in place.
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
    """A meta-path finder: the real spec of ``gymnasium``, registering once the module has run."""

    def __init__(self) -> None:
        self.busy = False  # inside our own lookup of the real spec

    def find_spec(self, name: str, path: Any = None, target: Any = None):
        if name != "gymnasium" or self.busy:
            return None
        self.busy = True
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self.busy = False
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run, finder = loader.exec_module, self

        def exec_module(module: Any) -> None:
            run(module)
            if finder in sys.meta_path:
                sys.meta_path.remove(finder)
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
