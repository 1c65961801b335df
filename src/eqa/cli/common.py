"""Helpers shared by the CLI sub-commands: the two consoles, progress bars, JSON output.

Unix conventions: a command's result (tables, summaries) goes to stdout through ``console``;
progress bars, status lines and errors go to stderr through ``log``; with ``--json`` stdout holds
only the JSON object.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from eqa.fileio import secondary_rank

# Under torchrun only rank 0 prints (every rank runs the same command).
_QUIET = secondary_rank()
console = Console(quiet=_QUIET)  # stdout: the result
log = Console(stderr=True, quiet=_QUIET)  # stderr: progress, status, errors
for _c in (console, log):
    if not _c.is_terminal:
        _c.width = max(_c.width, 120)  # logs and pipes: keep tables readable


@contextmanager
def progress_bar(description: str, total: int) -> Iterator:
    """A rich progress bar on stderr; yields ``advance(k)``."""
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=log,
        transient=False,
    ) as bar:
        task = bar.add_task(description, total=total)
        yield lambda k=1: bar.advance(task, k)


def _under_a_file(path: Path) -> Path | None:
    for parent in [path, *path.parents]:
        if parent.exists() and not parent.is_dir():
            return parent
    return None


def out_file(path: Path | None) -> Path | None:
    """Option callback for an output file: its folder must exist; it must not be a folder."""
    if path is None:
        return path
    if path.is_dir():
        raise typer.BadParameter(f"{path} is a folder; give a file name")
    blocker = _under_a_file(path.parent)
    if blocker is not None:
        raise typer.BadParameter(f"{path} lies under {blocker}, which is a file, not a folder")
    if not path.parent.exists():
        raise typer.BadParameter(f"folder {path.parent} does not exist; create it first")
    return path


def out_folder(path: Path | None) -> Path | None:
    """Option callback for an output folder (created as needed): not a file, not under one."""
    if path is None:
        return path
    blocker = _under_a_file(path)
    if blocker == path:
        raise typer.BadParameter(f"{path} is a file; give a folder")
    if blocker is not None:
        raise typer.BadParameter(f"{path} lies under {blocker}, which is a file, not a folder")
    return path


def finite(value: float | None) -> float | None:
    """Option callback: a finite number (not nan or inf)."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"must be a finite number, got {value}")
    return value


def _join_ray(value: str | None) -> str | None:
    if value is None:
        return None
    from eqa.parallel import use_ray

    try:
        log.print(use_ray(value))
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None
    return value


def ray_option() -> Any:
    """``--ray auto|HOST:PORT``: this command's worker processes become Ray actors."""
    return typer.Option(
        None,
        "--ray",
        metavar="auto|HOST:PORT",
        callback=_join_ray,
        help="Run the workers on a Ray cluster: auto (RAY_ADDRESS, else the `ray start` of this "
        "machine) or a head node's HOST:PORT. Results are the same as without it.",
    )


def user_errors() -> tuple[type[BaseException], ...]:
    """The errors a command reports as one clear line (exit 2) instead of a traceback."""
    from eqa.data.format import DatasetFormatError
    from eqa.fileio import FolderInUse
    from eqa.house.model import HouseFormatError

    return (ValueError, FileNotFoundError, DatasetFormatError, FolderInUse, HouseFormatError)


def emit_json(obj: Any) -> None:
    """Print one JSON object on stdout (the contract of every ``--json`` flag)."""
    sys.stdout.write(json.dumps(obj, indent=1) + "\n")


def fail(message: str) -> typer.Exit:
    """Print an error for people on stderr and return the exit to raise.

    With ``EQA_DEBUG=1`` in the environment the traceback of the error being handled is printed
    first (for bug reports: an internal error can surface as a ValueError too).
    """
    if os.environ.get("EQA_DEBUG"):
        import traceback

        traceback.print_exc()
    log.print(f"[bold red]error:[/] {message}", soft_wrap=True, markup=True)
    return typer.Exit(code=2)


# -- options with a fixed set of values: checked while parsing, offered by shell completion -------
# The names are written here so that `eqa --help` and completion never import torch; a test keeps
# them equal to the modules' own (eqa.models.nav.MODELS, eqa.evaluate.nav.ROWS, the presets).
SPLITS = ("train", "val", "test")
NAV_MODELS = ("reactive", "lstm", "reactive-q", "lstm-q", "pacman")
ANSWER_MODELS = ("vqa", "blind")
PPO_ANSWERERS = ("vqa", "vqa-nav")  # eqa.train.ppo.ANSWERERS
NAV_ROWS = ("Reactive", "LSTM", "Reactive+Q", "LSTM+Q", "PACMAN+Q", "PACMAN-RL+Q", "LSTM+Q-DAgger",
            "LSTM+Q-PPO", "LSTM+Q-PPO+Look", "Modular-CNN", "Modular-True",
            "Modular-CNN+AnswerStop", "Forward-only", "Random", "Question-only",
            "ShortestPath+VQA", "HumanNav")  # fmt: skip


def _preset_names(config: str) -> tuple[str, ...]:
    import tomllib
    from importlib.resources import files

    return tuple(tomllib.loads(files("eqa.configs").joinpath(config).read_text()))


def train_presets() -> tuple[str, ...]:
    """The presets of eqa/configs/train.toml (tiny, cpu, paper)."""
    return _preset_names("train.toml")


def dataset_presets() -> tuple[str, ...]:
    """The presets of eqa/configs/datasets.toml (tiny, eqa-v1, eqa-v1-x3, eqa-full, eqa-10k)."""
    return _preset_names("datasets.toml")


def choice(
    default: Any,
    flag: str,
    names: tuple[str, ...] | Any,
    help: str,
    **kw: Any,
) -> Any:
    """A typer option whose values must be among ``names`` (a tuple or a function giving one).

    A wrong value stops the command while its arguments are parsed, before any work, with the
    list of valid ones; shell completion (``eqa --install-completion``) offers them.
    """

    def valid() -> tuple[str, ...]:
        return names() if callable(names) else names

    def check(value: Any) -> Any:
        for v in value if isinstance(value, list) else [value]:
            if v is not None and v not in valid():
                raise typer.BadParameter(f"{v!r} is not one of {', '.join(valid())}")
        return value

    def complete(incomplete: str) -> list[str]:
        return [n for n in valid() if n.startswith(incomplete)]

    return typer.Option(default, flag, help=help, callback=check, autocompletion=complete, **kw)
