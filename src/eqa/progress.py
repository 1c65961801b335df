"""The progress protocol of long jobs.

``progress(description, total)`` is a context manager yielding ``advance(k)``. The CLI passes
rich progress bars; library callers may pass nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager


@contextmanager
def silent(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar that shows nothing."""
    yield lambda k=1: None
