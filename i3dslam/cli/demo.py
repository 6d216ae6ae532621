"""``i3dslam demo``: the README's run command, on an embedded default."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from .common import RichProgress, app, console, handle_errors, progress_bar


@app.command()
@handle_errors
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="folder for the demo's outputs"),
    seed: int = typer.Option(0, help="seed of the simulated world (the checkpoint's is 0)"),
    ckpt: Path = typer.Option(None, help="descriptor checkpoint (default: the shipped one)"),
    sim_preset: str = typer.Option("demo", help="sim preset of the demo dataset"),
):
    """Simulate, build the map database, localize, compare VO-only with fused APE.

    The campus world of the shipped checkpoint, with two traversals under conditions it
    never saw in training.
    """
    from ..evaluation.formatting import fmt
    from ..models.checkpoint import shipped_checkpoint
    from ..pipelines.demo import run_demo

    ckpt = ckpt or shipped_checkpoint("i3dloc")
    with progress_bar() as bar:
        summary = run_demo(out, ckpt, seed=seed, sim_preset=sim_preset, progress=RichProgress(bar))
    table = Table(title=f"i3dslam demo ({summary['model']}, {out})")
    for col in (
        "traversal",
        "condition",
        "frames",
        "localized (fused / online)",
        "VO APE (Sim3)",
        "fused APE",
        "online APE",
        "first fix",
        "real time",
    ):
        table.add_column(col)
    for row in summary["traversals"]:
        table.add_row(
            row["traversal"],
            row["condition"],
            str(row["frames"]),
            f"{fmt(row['localized_fraction'], '.0%')} / "
            f"{fmt(row['online_localized_fraction'], '.0%')}",
            fmt(row["vo_ape_sim3_m"], ".2f", " m"),
            fmt(row["fused_ape_m"], ".2f", " m"),
            fmt(row["fused_online_ape_m"], ".2f", " m"),
            fmt(row["time_to_first_fix_sec"], ".1f", " s"),
            f"{fmt(row['realtime_factor'], '.1f', 'x')} / "
            f"{fmt(row['realtime_factor_cpu'], '.1f', 'x')}",
        )
    console.print(table)
    console.print(
        "VO APE: Sim(3)-aligned; fused APE: no alignment (map frame), final "
        "smoothed estimate; online: each frame's pose when it was output; "
        "real time: wall / CPU-time factor at the camera rate"
    )
    console.print(f"runs, plots and metrics in [bold]{out}[/bold]; preview: {summary['preview']}")
