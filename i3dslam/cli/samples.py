"""``i3dslam samples``: training samples of many procedural worlds (one ``.npz`` per world)."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from ..config import preset_path
from ..errors import ConfigError
from .common import RichProgress, app, console, handle_errors, progress_bar


@app.command()
@handle_errors
def samples(
    config: str = typer.Option("general", help="sim preset name (configs/sim/) or a YAML path"),
    split: str = typer.Option("train", help="train, val or test: whose seeds to generate"),
    out: Path = typer.Option(..., help="folder of <world>_<seed>.npz files"),
    worlds: str = typer.Option(None, help="comma-separated world types (default: all)"),
    max_worlds: int = typer.Option(None, min=1, help="stop after this many worlds"),
):
    """Render 64x64 training samples (images and map range projections, all rotations) of
    the split's worlds; complete files are kept, so an interrupted run resumes."""
    from ..sim.samples import simulate_samples
    from ..sim.samples_config import SPLITS, load_samples_config

    if split not in SPLITS:
        raise ConfigError(f"--split {split}: choose one of {', '.join(SPLITS)}")
    cfg = load_samples_config(preset_path("sim", config))
    names = worlds.split(",") if worlds else None
    if names and (bad := [w for w in names if w not in cfg.worlds]):
        raise ConfigError(f"--worlds: {', '.join(bad)} not in {config}")
    todo = cfg.worlds_of(split, names)[:max_worlds]
    t0, n_samples = time.perf_counter(), 0
    with progress_bar() as bar:
        overall = bar.add_task(f"{split} worlds", total=len(todo))
        for world, seed in todo:
            before = set(bar.task_ids)
            path = simulate_samples(
                world, seed, cfg, out / f"{world}_{seed}.npz", split, RichProgress(bar)
            )
            n_samples += _count(path)
            for task_id in set(bar.task_ids) - before:  # keep one line per run, not per world
                bar.remove_task(task_id)
            bar.advance(overall)
    console.print(
        f"{len(todo)} worlds, {n_samples} samples in {out} ({time.perf_counter() - t0:.0f} s)"
    )


def _count(path: Path) -> int:
    import numpy as np

    with np.load(path) as f:
        return len(f["positions_xyz"])
