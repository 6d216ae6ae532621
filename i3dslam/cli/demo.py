"""``i3dslam demo``: the README's run command, on an embedded default."""

from __future__ import annotations

from pathlib import Path

import typer

from ..config import SimConfig, load_preset
from .common import RichProgress, app, console, handle_errors, progress_bar

# --------------------------------------------------------------------------- demo


@app.command()
@handle_errors
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="folder for the demo's outputs"),
    seed: int = typer.Option(0, help="seed of the simulated world"),
):
    """Run the demo on an embedded default: simulate a tiny campus and preview it."""
    from ..preview import write_preview
    from ..sim.simulate import simulate

    dataset_dir = out / "dataset"
    config = load_preset("sim", "tiny", SimConfig)
    # Only replace a dataset that an earlier demo wrote.
    overwrite = (dataset_dir / "sim_config.yaml").is_file()
    with progress_bar() as bar:
        simulate("campus", config, seed, dataset_dir, overwrite=overwrite,
                 progress=RichProgress(bar))  # fmt: skip
    sheet = write_preview(dataset_dir, out / "preview.png")
    console.print(f"dataset: [bold]{dataset_dir}[/bold]\npreview: [bold]{sheet}[/bold]")
