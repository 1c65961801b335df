"""Atomic writes: every file the project writes appears whole or not at all.

A writer writes a temporary file beside the target (same folder, so the rename is atomic on
POSIX) and renames it over the target only when the write finished; on any error the temporary
file is removed, so neither a half-written file nor a stray ``*.tmp`` is left behind. Files get
the permissions of a plain ``open`` (the user's umask), not ``mkstemp``'s 0600.
"""

from __future__ import annotations

import functools
import inspect
import io
import os
import secrets
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def _temp_name(path: Path) -> Path:
    # Keep the suffix, so that writers choosing a format by extension (imageio, matplotlib,
    # trimesh) still see it; the random part keeps two concurrent writers apart.
    return path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.tmp{path.suffix}")


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write ``path``'s content to; renamed over ``path`` on success.

    Creates the parent folder. Use it for writers that want a file name::

        with atomic_path(out) as tmp:
            imageio.imwrite(tmp, frames)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def cached_arrays(
    path: str | os.PathLike, key: str, make: Callable[[], dict[str, Any]]
) -> dict[str, Any]:
    """The arrays of the ``.npz`` at ``path`` if it was saved under ``key``, else ``make()``'s.

    A missing, unreadable or stale file is replaced, atomically, by what ``make`` returns (a
    dict of numpy arrays), saved with ``key`` beside them.
    """
    import numpy as np

    try:
        with np.load(path) as z:
            if str(z["key"]) == key:
                return {k: z[k] for k in z.files if k != "key"}
    except (OSError, KeyError, ValueError):
        pass
    arrays = make()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, key=np.array(key), **arrays)
    atomic_write_bytes(path, buf.getvalue())
    return arrays


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


_HELD: set[str] = set()  # the lock files this process holds


class FolderInUse(RuntimeError):
    """Another process is writing into the same output folder."""


@contextmanager
def folder_lock(folder: str | os.PathLike, what: str) -> Iterator[Path]:
    """Hold an exclusive OS lock on ``folder`` (created) while writing into it.

    A second writer fails at once with :class:`FolderInUse`, naming the holder's process and
    command; the lock goes with the process however it ends (``kill -9`` included), so a stale
    lock never blocks anyone. ``what`` describes the holder for that message.
    """
    import fcntl
    import time

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".eqa.lock"
    key = str(path.resolve())
    if key in _HELD:  # this process holds it already (a stage run by another): re-entrant
        yield folder
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 1000).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise FolderInUse(
            f"{folder} is in use by {holder}; wait for it to finish, or write somewhere else"
        ) from None
    try:
        os.ftruncate(fd, 0)
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        os.pwrite(fd, f"pid {os.getpid()} ({what}, since {stamp})".encode(), 0)
        _HELD.add(key)
        yield folder
    finally:
        _HELD.discard(key)
        os.close(fd)  # releases the lock


def secondary_rank() -> bool:
    """True in a torchrun rank other than 0: it neither holds folder locks nor prints."""
    return os.environ.get("RANK", "0") != "0"


def locked(arg: str, what: str) -> Callable:
    """Decorator: hold :func:`folder_lock` on the folder given as argument ``arg`` for the call."""

    def decorate(fn: Callable) -> Callable:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            if secondary_rank():  # torchrun: rank 0 writes, and holds the lock
                return fn(*args, **kwargs)
            folder = sig.bind(*args, **kwargs).arguments[arg]
            with folder_lock(folder, what):
                return fn(*args, **kwargs)

        return wrapper

    return decorate


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (what a stored result was computed from)."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def source_digest(root: str | os.PathLike) -> str:
    """SHA-256 of every ``*.py`` file under ``root``: their paths (relative) and their bytes."""
    import hashlib

    root = Path(root)
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def code_digest() -> str:
    """:func:`source_digest` of the eqa package itself, once per process.

    Stored results depend on the code that made them (a navigator's knobs are module
    constants), so every :class:`JobStore` keys on this: an edit anywhere in the package, even
    one that changes no result, starts a store afresh instead of mixing two versions' results.
    """
    import eqa

    return source_digest(Path(eqa.__file__).parent)


class JobStore:
    """Finished jobs' results, one file each, so that long work resumes where it stopped.

    ``spec`` names everything the results depend on (the inputs' digests, the config; plain
    JSON values); its hash with the package's version and source (:func:`code_digest`) makes the
    folder's ``key.json``, and a folder holding another key's results is emptied when opened.
    Each result is stored with a ``tag`` (the job's own description, such as its house and
    questions) and read back only for the same tag; a file that does not unpickle (another
    version's classes) counts as not stored. Files are written under a temporary name and
    renamed, so a kill mid-write leaves no half result. The results are pickles: read only
    folders this program wrote.
    """

    def __init__(self, folder: str | os.PathLike, spec: dict):
        """Open (or start) the store in ``folder`` for work of ``spec``."""
        import hashlib
        import json
        import shutil

        from eqa import __version__

        text = json.dumps({"spec": spec, "eqa": __version__, "code": code_digest()}, sort_keys=True)
        key = hashlib.sha256(text.encode()).hexdigest()[:16]
        self.folder = Path(folder)
        key_file = self.folder / "key.json"
        if self.folder.exists() and (
            not key_file.exists() or json.loads(key_file.read_text()).get("key") != key
        ):
            shutil.rmtree(self.folder)  # results of other inputs or another config
        if not key_file.exists():
            atomic_write_text(key_file, json.dumps({"key": key}))

    def _path(self, name: str) -> Path:
        return self.folder / f"{name}.pkl"

    def get(self, name: str, tag):
        """The result stored under ``name`` for ``tag``, or None."""
        import pickle

        path = self._path(name)
        if not path.exists():
            return None
        try:
            with open(path, "rb") as f:
                saved_tag, value = pickle.load(f)
        except Exception:  # noqa: BLE001 - unreadable: run the job again, and overwrite it
            return None
        return value if saved_tag == tag else None

    def put(self, name: str, tag, value) -> None:
        """Keep ``value``, the result of the job ``tag``, under ``name``."""
        import pickle

        atomic_write_bytes(self._path(name), pickle.dumps((tag, value), protocol=5))

    def remove(self) -> None:
        """Delete the store (the work it resumes is finished)."""
        import shutil

        shutil.rmtree(self.folder, ignore_errors=True)
