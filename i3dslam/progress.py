"""A minimal progress interface so library code can report long work without knowing rich.

Library functions take ``progress: Progress | None``; the CLI passes a rich-backed one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol


class Progress(Protocol):
    def task(self, description: str, total: int) -> Callable[[int], None]:
        """Start a task of ``total`` steps; returns ``advance(n_steps)``."""
        ...


class NoProgress:
    """The default: reports nothing."""

    def task(self, description: str, total: int) -> Callable[[int], None]:
        return lambda n=1: None
