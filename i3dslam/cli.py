"""The ``i3dslam`` command line: a thin shell over the library.

Each command parses its options, calls one library function, shows progress and prints the
result. Every ``I3dslamError`` becomes one red line on stderr and exit code 1.
"""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from pathlib import Path

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
from rich.progress import Progress as RichProgressBar
from rich.table import Table

from .config import WORLD_NAMES, SimConfig, load_preset
from .errors import I3dslamError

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


def handle_errors(command: Callable) -> Callable:
    """Known errors -> one line and exit code 1; Ctrl-C -> exit code 130."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except I3dslamError as exc:
            err_console.print(f"[bold red]error:[/bold red] {exc}", highlight=False)
            raise typer.Exit(1) from None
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


# --------------------------------------------------------------------------- sim


def _print_conditions() -> None:
    from .sim.conditions import CONDITIONS

    table = Table(title="Simulated conditions")
    table.add_column("name")
    table.add_column("where")
    table.add_column("description")
    for name, condition in CONDITIONS.items():
        table.add_row(name, "indoor" if condition.indoor else "outdoor", condition.description)
    console.print(table)


@app.command()
@handle_errors
def sim(
    world: str = typer.Option(None, help=f"world to generate: {', '.join(WORLD_NAMES)}"),
    preset: str = typer.Option("small", help="sim preset name (configs/sim/) or a YAML path"),
    seed: int = typer.Option(0, help="seed of the world and every traversal"),
    out: Path = typer.Option(None, help="dataset folder to write"),
    overwrite: bool = typer.Option(False, help="replace a non-empty output folder"),
    list_conditions: bool = typer.Option(False, "--list-conditions", help="list and exit"),
):
    """Simulate a world: LiDAR map + 360-degree camera traversals under several conditions."""
    if list_conditions:
        _print_conditions()
        return
    if world is None or out is None:
        raise typer.BadParameter("--world and --out are required (or --list-conditions)")
    if world not in WORLD_NAMES:
        raise typer.BadParameter(f"unknown world '{world}' (choose {', '.join(WORLD_NAMES)})")
    from .sim.simulate import simulate

    config = load_preset("sim", preset, SimConfig)
    with progress_bar() as bar:
        path = simulate(world, config, seed, out, overwrite=overwrite, progress=RichProgress(bar))
    console.print(f"dataset written to [bold]{path}[/bold]")


# --------------------------------------------------------------------------- inspect / preview


@app.command()
@handle_errors
def inspect(dataset: Path = typer.Argument(..., help="dataset folder")):
    """Validate a dataset folder and summarize its map and traversals."""
    from .dataset import Dataset

    ds = Dataset.open(dataset)
    table = Table(title=f"{dataset}  (map: {len(ds.map_points())} points)")
    for col in ("sequence", "split", "world", "condition", "frames", "length (m)", "resolution"):
        table.add_column(col)
    for split in ("train", "eval"):
        for seq in ds.split(split):
            cam = seq.meta.camera
            length = f"{seq.poses_gt.path_length_m():.1f}"
            row = (seq.name, split, seq.meta.world, seq.meta.condition, str(len(seq)), length)
            table.add_row(*row, f"{cam.width}x{cam.height}")
    console.print(table)


@app.command()
@handle_errors
def preview(
    dataset: Path = typer.Argument(..., help="dataset folder"),
    out: Path = typer.Option(None, help="PNG to write (default DATASET/preview.png)"),
    frame: int = typer.Option(None, help="frame of the first traversal to show (default: middle)"),
):
    """Write a PNG sheet: one place under every condition next to its map range projection."""
    from .preview import write_preview

    path = write_preview(dataset, out, frame)
    console.print(f"preview written to [bold]{path}[/bold]")


# --------------------------------------------------------------------------- demo


@app.command()
@handle_errors
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="folder for the demo's outputs"),
    seed: int = typer.Option(0, help="seed of the simulated world"),
):
    """Run the demo on an embedded default: simulate a tiny campus and preview it."""
    from .preview import write_preview
    from .sim.simulate import simulate

    dataset_dir = out / "dataset"
    config = load_preset("sim", "tiny", SimConfig)
    # Only replace a dataset that an earlier demo wrote.
    overwrite = (dataset_dir / "sim_config.yaml").is_file()
    with progress_bar() as bar:
        simulate("campus", config, seed, dataset_dir, overwrite=overwrite,
                 progress=RichProgress(bar))  # fmt: skip
    sheet = write_preview(dataset_dir, out / "preview.png")
    console.print(f"dataset: [bold]{dataset_dir}[/bold]\npreview: [bold]{sheet}[/bold]")


def main() -> None:
    sys.exit(app())
