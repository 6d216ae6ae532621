"""Shared pieces of the ``i3dslam`` command line: the app, consoles, progress, errors.

Each command parses its options, calls one library function, shows progress and prints the
result. Every ``I3dslamError`` becomes one red line on stderr and exit code 1.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
from rich.progress import Progress as RichProgressBar

from ..errors import I3dslamError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Localize a 360-degree camera in a prior LiDAR map (i3dLoc + iSAM2).",
)
console = Console()
err_console = Console(stderr=True)


class RichProgress:
    """``i3dslam.progress.Progress`` drawn with rich bars."""

    def __init__(self, bar: RichProgressBar) -> None:
        self.bar = bar

    def task(self, description: str, total: int) -> Callable[[int], None]:
        task_id = self.bar.add_task(description, total=total)
        return lambda n=1: self.bar.advance(task_id, n)


def progress_bar() -> RichProgressBar:
    return RichProgressBar(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=False,
    )


def one_line(text: str) -> str:
    """Lines of a message joined into one (messages of libraries may span several)."""
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _fail(message: str) -> typer.Exit:
    err_console.print(
        f"[bold red]error:[/bold red] {one_line(message)}",
        highlight=False,
        markup=True,
        soft_wrap=True,
    )
    return typer.Exit(1)


def handle_errors(command: Callable) -> Callable:
    """Known errors, and files that cannot be read or written -> one line and exit code 1;
    Ctrl-C -> exit code 130."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except I3dslamError as exc:
            raise _fail(escape(str(exc))) from None
        except OSError as exc:  # disk full, permissions, a path that vanished mid-run
            where = f"{exc.filename}: " if exc.filename else ""
            raise _fail(escape(f"{where}{exc.strerror or exc}")) from None
        except KeyboardInterrupt:
            err_console.print("[yellow]interrupted[/yellow]")
            raise typer.Exit(130) from None

    return wrapper


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="log progress details")):
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(message)s",
        handlers=[RichHandler(console=err_console, show_path=False)],
    )
