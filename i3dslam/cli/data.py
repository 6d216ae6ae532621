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


def _sequence_row(seq, split: str) -> tuple[str, ...]:
    cam = seq.meta.camera
    length = "-" if seq.poses_gt is None else f"{seq.poses_gt.path_length_m():.1f}"
    duration = f"{seq.t_sec[-1] - seq.t_sec[0]:.1f}"
    kinds = sorted({Path(n).suffix for n in seq.image_files})
    scans = seq.root / "scans" / "timestamps.txt"
    n_scans = str(sum(1 for _ in scans.open())) if scans.is_file() else "-"
    return (
        seq.name,
        split,
        seq.meta.source,
        seq.meta.condition,
        str(len(seq)),
        duration,
        length,
        f"{cam.width}x{cam.height} {'/'.join(kinds)}",
        n_scans,
    )


@app.command()
@handle_errors
def inspect(
    dataset: Path = typer.Argument(..., help="dataset folder, or one sequence folder"),
    decode: bool = typer.Option(True, help="decode every image (finds corrupt files)"),
):
    """Validate a dataset (or one imported sequence), decode its images, summarize it."""
    from ..dataset import Dataset, Sequence

    if (dataset / "meta.yaml").is_file():
        rows, title = [(Sequence.open(dataset), "-")], f"{dataset}"
    else:
        ds = Dataset.open(dataset)
        rows = [(seq, split) for split in ("train", "eval") for seq in ds.split(split)]
        title = f"{dataset}  (map: {len(ds.map_points())} points)"
    if decode:
        with progress_bar() as bar:
            for seq, _ in rows:
                seq.verify_images(RichProgress(bar).task(f"decode {seq.name}", len(seq)))
    table = Table(title=title)
    for col in (
        "sequence",
        "split",
        "source",
        "condition",
        "frames",
        "duration (s)",
        "gt length (m)",
        "images",
        "scans",
    ):
        table.add_column(col)
    for seq, split in rows:
        table.add_row(*_sequence_row(seq, split))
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
