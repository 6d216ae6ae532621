"""Data commands: ``sim``, ``inspect``, ``preview``."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ..config import WORLD_NAMES, SimConfig, load_preset
from .common import RichProgress, app, console, handle_errors, progress_bar

# --------------------------------------------------------------------------- sim


def _print_conditions() -> None:
    from ..sim.conditions import CONDITIONS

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
    from ..run_folder import run_folder
    from ..sim.simulate import simulate

    with run_folder(out, overwrite) as tmp_dir, progress_bar() as bar:
        config = load_preset("sim", preset, SimConfig)
        simulate(world, config, seed, tmp_dir, overwrite=True, progress=RichProgress(bar))
    console.print(f"dataset written to [bold]{out}[/bold]")


# --------------------------------------------------------------------------- inspect / preview


@app.command()
@handle_errors
def inspect(dataset: Path = typer.Argument(..., help="dataset folder")):
    """Validate a dataset folder and summarize its map and traversals."""
    from ..dataset import Dataset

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
    from ..preview import write_preview

    path = write_preview(dataset, out, frame)
    console.print(f"preview written to [bold]{path}[/bold]")
