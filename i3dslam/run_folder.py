"""Outputs that never mix runs: a run is written aside and moved into place when complete.

``run_folder(out, overwrite)`` checks ``out`` before any work (not an existing file, not a
folder with results unless ``overwrite``, a parent that can be written), yields a fresh
temporary folder ``.<name>.partial-<pid>`` beside it and, when the block completes, renames
it to ``out`` (replacing the old folder only then). When the block fails the old ``out`` is
untouched; what the run had written so far is kept as ``<name>.incomplete`` (marked by an
``INCOMPLETE.txt`` saying why) after an interrupt or an unexpected error, and dropped after
a known error (bad input: nothing worth keeping). ``output_file(out)`` does the same for one
file: written as ``.<stem>.partial-<pid><suffix>`` and renamed over ``out`` when complete.
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import DataError, I3dslamError

logger = logging.getLogger(__name__)

INCOMPLETE_MARKER = "INCOMPLETE.txt"


def _check_parent(out: Path) -> None:
    """The nearest existing ancestor of ``out`` must be a writable folder."""
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise DataError(f"{out}: cannot be created, {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise DataError(f"{out}: cannot be written (no write permission in {parent})")


def check_output_folder(out: str | Path, overwrite: bool = False) -> Path:
    """Raise ``DataError`` unless ``out`` can receive a new run folder."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: exists and is a file, not a folder (choose another --out)")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise DataError(f"{out}: holds results of an earlier run (pass --overwrite to replace)")
    _check_parent(out)
    return out


def check_output_file(out: str | Path) -> Path:
    """Raise ``DataError`` unless ``out`` can be written as a file (replacing an old one)."""
    out = Path(out)
    if out.is_dir():
        raise DataError(f"{out}: is a folder, expected a file path")
    _check_parent(out)
    return out


def _make_dir(path: Path, out: Path) -> None:
    try:
        path.mkdir(parents=True)
    except OSError as exc:
        raise DataError(f"{out}: cannot be written ({exc.strerror})") from None


@contextmanager
def run_folder(out: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary run folder beside ``out``; it becomes ``out`` when the block ends."""
    out = check_output_folder(out, overwrite)
    tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    _make_dir(tmp, out)
    try:
        yield tmp
    except I3dslamError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except BaseException as exc:
        _keep_incomplete(tmp, out, exc)
        raise
    _move_into_place(tmp, out)


def _keep_incomplete(tmp: Path, out: Path, exc: BaseException) -> None:
    """Rename ``tmp`` to ``<out>.incomplete`` with a marker, or drop it when it is empty."""
    if not any(tmp.iterdir()):
        tmp.rmdir()
        return
    why = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
    (tmp / INCOMPLETE_MARKER).write_text(f"run into {out} did not complete: {why}\n")
    partial = out.with_name(out.name + ".incomplete")
    if partial.is_dir():
        shutil.rmtree(partial)
    tmp.rename(partial)
    logger.warning("partial results of the unfinished run kept in %s", partial)


def _move_into_place(tmp: Path, out: Path) -> None:
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    if out.is_dir():
        out.rename(old)
    tmp.rename(out)
    if old.is_dir():
        shutil.rmtree(old)


@contextmanager
def output_file(out: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``out`` (same suffix); it replaces ``out`` at the end."""
    out = check_output_file(out)
    if not out.parent.is_dir():
        _make_dir(out.parent, out)
    tmp = out.with_name(f".{out.stem}.partial-{os.getpid()}{out.suffix}")
    try:
        yield tmp
        if not tmp.is_file():
            raise DataError(f"{out}: nothing was written")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
