"""The ``i3dslam`` command line: a thin shell over the library.

Each command parses its options, calls one library function, shows progress and prints the
result. Every ``I3dslamError`` becomes one red line on stderr and exit code 1. Commands live
in one module per area; importing them registers them on ``app``.
"""

from __future__ import annotations

import sys

from . import data, demo, importers, localize, models, samples, vo  # noqa: F401  (registers)
from .common import app


def main() -> None:
    sys.exit(app())


__all__ = ["app", "main"]
