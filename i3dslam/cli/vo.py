"""Visual-odometry commands: ``vo`` (track a sequence) and ``eval-vo`` (score a run)."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table

from ..config import CONFIG_DIR, load_config
from .common import RichProgress, app, console, handle_errors, progress_bar

DEFAULT_VO_CONFIG = CONFIG_DIR / "vo" / "default.yaml"


@app.command()
@handle_errors
def vo(
    sequence: Path = typer.Argument(..., help="sequence folder (images/, poses_gt.tum, meta.yaml)"),
    out: Path = typer.Option(..., help="run folder to write"),
    config: Path = typer.Option(DEFAULT_VO_CONFIG, help="VO config YAML"),
    max_frames: int = typer.Option(None, min=1, help="track only the first frames"),
    overwrite: bool = typer.Option(False, help="replace an earlier run in --out"),
):
    """Monocular visual odometry on an equirect sequence -> vo.tum + keyframes in a run folder."""
    from ..dataset import Sequence
    from ..run_folder import run_folder
    from ..vo.config import VOConfig
    from ..vo.run import run_vo

    with run_folder(out, overwrite) as tmp_dir, progress_bar() as bar:
        vo_config, seq = load_config(config, VOConfig), Sequence.open(sequence)
        run_vo(seq, vo_config, tmp_dir, RichProgress(bar), max_frames=max_frames)
    run_dir = out
    stats = json.loads((run_dir / "vo_stats.json").read_text())
    console.print(
        f"{stats['tracked_frames']}/{stats['frames']} frames tracked in {stats['segments']} "
        f"segment(s), {stats['keyframes']} keyframes, {stats['lost_frames']} lost, "
        f"{stats['fps']:.1f} fps -> [bold]{run_dir}[/bold]"
    )


@app.command("eval-vo")
@handle_errors
def eval_vo(
    run_dir: Path = typer.Argument(..., help="run folder written by 'i3dslam vo'"),
    gt: Path = typer.Option(..., help="ground truth TUM (SEQ_DIR/poses_gt.tum)"),
):
    """APE (Sim(3)) and RPE per 10 m of a VO run, per segment and overall -> vo_metrics.json."""
    from ..evaluation.formatting import fmt
    from ..evaluation.vo_eval import evaluate_vo

    metrics = evaluate_vo(run_dir, gt)
    table = Table(title=f"VO vs {gt}  (APE: Sim(3) aligned per segment)")
    for col in ("segment", "poses", "length (m)", "APE rmse (m)", "RPE (% / 10 m)", "note"):
        table.add_column(col)
    for row in metrics["segments"]:
        note = row["ape_note"] or row["rpe_note"] or ""
        table.add_row(
            str(row["segment_id"]),
            str(row["n_poses"]),
            f"{row['length_m']:.1f}",
            fmt(row["ape_rmse_m"]),
            fmt(row["rpe_percent"], ".2f"),
            note,
        )
    o = metrics["overall"]
    table.add_row(
        "overall",
        str(o["n_poses"]),
        f"{o['tracked_length_m']:.1f}",
        fmt(o["ape_rmse_m"]),
        fmt(o["rpe_percent"], ".2f"),
        f"{o['tracked_fraction']:.0%} of frames tracked, length-weighted",
        style="bold",
    )
    console.print(table)
    console.print(f"metrics written to [bold]{Path(run_dir) / 'vo_metrics.json'}[/bold]")
