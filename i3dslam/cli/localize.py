"""Localization commands: ``localize`` (a sequence in a map), ``fuse`` (odometry + priors
files -> a map-frame trajectory) and ``eval`` (score a localization run folder)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from ..config import CONFIG_DIR, load_config
from ..errors import DataError
from .common import RichProgress, app, console, handle_errors, progress_bar

DEFAULT_LOCALIZE_CONFIG = CONFIG_DIR / "localize" / "default.yaml"
DEFAULT_BACKEND_CONFIG = CONFIG_DIR / "backend" / "default.yaml"


# --------------------------------------------------------------------------- localize


@app.command()
@handle_errors
def localize(
    sequence: Path = typer.Argument(..., help="sequence folder (images/, poses_gt.tum, meta.yaml)"),
    db: Path = typer.Option(..., help="map database (.npz, from the map-building command)"),
    ckpt: Path = typer.Option(None, help="descriptor model (default: the shipped i3dloc_small.pt)"),
    out: Path = typer.Option(..., help="run folder to write"),
    config: Path = typer.Option(DEFAULT_LOCALIZE_CONFIG, help="localize config YAML"),
    gt: str = typer.Option("auto", help="ground truth: auto (SEQ/poses_gt.tum), a TUM path, none"),
    max_frames: int = typer.Option(None, min=1, help="localize only the first frames"),
    overwrite: bool = typer.Option(False, help="replace an earlier run in --out"),
    other_ckpt: bool = typer.Option(
        False, "--allow-other-ckpt", help="use a database built with another checkpoint"
    ),
):
    """Localize a 360-degree sequence in a prior map online: VO + i3dLoc retrieval + iSAM2."""
    from ..dataset import Sequence
    from ..geometry import read_tum
    from ..loc.config import LocalizeConfig
    from ..loc.database import MapDatabase
    from ..loc.localize_run import localize as run_localize
    from ..models import load_checkpoint
    from ..pipelines.localize_eval import evaluate_and_plot
    from ..run_folder import check_output_folder, run_folder

    check_output_folder(out, overwrite)
    loc_config = load_config(config, LocalizeConfig)
    seq = Sequence.open(sequence)
    if gt == "none":
        traj_gt = None
    elif gt == "auto":
        traj_gt = seq.poses_gt
    else:
        traj_gt = read_tum(Path(gt))
    if ckpt is None:
        from ..models.checkpoint import shipped_checkpoint

        ckpt = shipped_checkpoint("i3dloc")
    database = MapDatabase.load(db)
    model, _, _ = load_checkpoint(ckpt, loc_config.device)
    database.check_checkpoint(ckpt, allow_other=other_ckpt)
    n = len(seq) if max_frames is None else min(max_frames, len(seq))
    with run_folder(out, overwrite) as tmp_dir, progress_bar() as bar:
        task = bar.add_task(f"localize {seq.name}", total=n)
        on_frame = _running_error_text(bar, task, seq.name, with_gt=traj_gt is not None)
        run_localize(
            seq,
            database,
            model,
            loc_config,
            tmp_dir,
            gt=traj_gt,
            on_frame=on_frame,
            max_frames=max_frames,
        )
    scores = None if traj_gt is None else evaluate_and_plot(out, traj_gt, seq.name)
    _print_localize_summary(out, scores)


def _running_error_text(bar, task, name: str, with_gt: bool):
    """``on_frame`` callback: advance the bar, show the localized share and running error."""
    state = {"n": 0, "localized": 0, "sq_sum": 0.0, "n_err": 0}

    def on_frame(step, error_m: float | None) -> None:
        state["n"] += 1
        state["localized"] += step.localized
        text = f"localize {name}  {state['localized'] / state['n']:4.0%} localized"
        if error_m is not None:
            state["sq_sum"] += error_m**2
            state["n_err"] += 1
            rmse = math.sqrt(state["sq_sum"] / state["n_err"])
            text += f"  err {error_m:6.2f} m (rmse {rmse:.2f} m)"
        elif with_gt:
            text += "  err    -"
        bar.update(task, advance=1, description=text)

    return on_frame


def _print_localize_summary(run_dir: Path, scores: dict | None) -> None:
    m = json.loads((run_dir / "metrics.json").read_text())
    line = (
        f"{m['n_localized']}/{m['n_frames']} frames localized, {m['n_keyframes']} keyframes, "
        f"{m['n_priors']} priors ({m['backend']['n_priors_accepted']} accepted), "
        f"{m['realtime_factor']:.1f}x real time, peak RSS {m['peak_rss_mb']:.0f} MB"
    )
    console.print(line)
    if scores is not None:
        _print_eval_table(scores)
    console.print(f"run folder: [bold]{run_dir}[/bold]")


# --------------------------------------------------------------------------- fuse


@app.command()
@handle_errors
def fuse(
    odometry: Path = typer.Option(..., help="odometry TUM file (T_odom_cam, increasing times)"),
    priors: Path = typer.Option(..., help="priors file: 't x y z sigma_m' lines, map frame"),
    out: Path = typer.Option(..., help="fused TUM trajectory to write (localized poses only)"),
    odometry_scale: str = typer.Option("unknown", help="metric | unknown (monocular)"),
    config: Path = typer.Option(DEFAULT_BACKEND_CONFIG, help="back-end config YAML"),
    segments: Path = typer.Option(
        None, help="segment id per odometry pose, one integer a line (tracking-loss breaks)"
    ),
):
    """Fuse any odometry with map-frame position priors (robust iSAM2 Sim(3) graph)."""
    from ..backend import BackendConfig, read_priors
    from ..backend import fuse as run_fuse
    from ..backend.gravity import require_gravity
    from ..geometry import read_tum, write_tum
    from ..run_folder import check_output_file, output_file

    if odometry_scale not in ("metric", "unknown"):
        raise typer.BadParameter(
            f"--odometry-scale must be metric or unknown, not {odometry_scale}"
        )
    check_output_file(out)
    backend_config = load_config(config, BackendConfig)
    traj = read_tum(odometry)
    prior_set = read_priors(priors)
    segment_ids = None if segments is None else read_segment_ids(segments, len(traj))
    require_gravity(traj, prior_set, backend_config.up_axis_cam, priors)  # z-up map?
    with progress_bar() as bar:
        result = run_fuse(
            traj, prior_set, backend_config, odometry_scale, RichProgress(bar), segment_ids
        )
    with output_file(out) as tmp_path:
        write_tum(tmp_path, result.trajectory)
    s = result.summary()
    scales = ", ".join(f"segment {k}: {v:.4g}" for k, v in sorted(s["scale_per_segment"].items()))
    console.print(
        f"{s['n_localized']}/{s['n_poses']} poses localized; priors: {s['n_priors_matched']}/"
        f"{s['n_priors']} matched, {s['n_inliers']} inliers, {s['n_priors_gated_out']} gated "
        f"out, {s['n_priors_ransac_out']} RANSAC outliers; scale (m per odometry unit): "
        f"{scales or '-'}"
    )
    console.print(f"fused trajectory written to [bold]{out}[/bold]")


def read_segment_ids(path: Path, n_poses: int) -> np.ndarray:
    """Segment ids ``[n_poses]`` from a text file: one integer per odometry pose, in order
    (blank lines and ``#`` comments ignored); errors name the file and line."""
    from ..geometry import read_numeric_rows

    path = Path(path)
    rows, line_numbers = read_numeric_rows(path, 1, "segments", what="segment ids")
    ids = rows[:, 0]
    bad = np.flatnonzero(ids != np.round(ids))
    if len(bad):
        raise DataError(f"{path}:{line_numbers[bad[0]]}: expected one integer segment id")
    if len(ids) != n_poses:
        raise DataError(f"{path}: {len(ids)} segment ids for {n_poses} odometry poses")
    return ids.astype(int)


# --------------------------------------------------------------------------- eval


@app.command("eval")
@handle_errors
def eval_run(
    run_dir: Path = typer.Argument(..., help="run folder written by 'i3dslam localize'"),
    gt: Path = typer.Option(..., help="ground truth TUM (SEQ_DIR/poses_gt.tum)"),
):
    """APE / RPE of a localization run: fused without alignment, VO-only with Sim(3)."""
    from ..evaluation.run_eval import evaluate_run

    result = evaluate_run(run_dir, gt)
    _print_eval_table(result)
    console.print(f"metrics written to [bold]{Path(run_dir) / 'eval.json'}[/bold]")


def _print_eval_table(result: dict) -> None:
    from ..evaluation.formatting import fmt

    table = Table(title=f"{result['run_dir']} vs {result['gt']}")
    for col in (
        "trajectory",
        "alignment",
        "poses",
        "APE rmse (m)",
        "APE mean (m)",
        "APE max (m)",
        f"RPE ({result['delta_m']:g} m, %)",
        "note",
    ):
        table.add_column(col)
    for key, label in (
        ("fused", "fused (smoothed)"),
        ("fused_online", "fused (online)"),
        ("fused_keyframes", "fused keyframes"),
    ):
        row = result.get(key)
        if row is None:
            continue
        a, r = row["ape"] or {}, row["rpe"] or {}
        table.add_row(
            label,
            "none",
            str(row["n_poses"]),
            fmt(a.get("rmse_m")),
            fmt(a.get("mean_m")),
            fmt(a.get("max_m")),
            fmt(r.get("mean_percent"), ".2f"),
            row["note"] or "",
        )
    vo = result["vo"]
    table.add_row(
        "VO only",
        "sim3 per segment",
        str(sum(s["n_poses"] for s in vo["segments"])),
        fmt(vo["ape_rmse_m"]),
        "-",
        "-",
        fmt(vo["rpe_percent"], ".2f"),
        f"{vo['n_segments']} segment(s)",
    )
    console.print(table)
    ratio = result["ape_ratio_fused_to_vo"]
    fraction = result["fused"]["localized_fraction"]
    console.print(f"fused / VO APE: {fmt(ratio)}; localized: {fraction:.0%} of frames")
