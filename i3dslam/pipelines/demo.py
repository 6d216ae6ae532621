"""The demo recipe: simulate -> map database -> localize every eval traversal -> table.

It uses the ``demo`` sim preset: the campus world the shipped checkpoint was trained on
(same seed, same LiDAR map) with new eval traversals under conditions the checkpoint never
saw. Each stage is an ordinary library call; the run folder holds their outputs::

    OUT/dataset/        simulated dataset (map + eval traversals)
    OUT/map_db.npz      descriptors of the map keyframes
    OUT/runs/<name>/    one localize run per traversal (fused.tum, vo.tum, plots, metrics)
    OUT/preview.png     the dataset's preview sheet
    OUT/demo.json       the summary table
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from ..config import SimConfig, load_preset
from ..dataset import Dataset
from ..progress import NoProgress, Progress

log = logging.getLogger(__name__)

DEMO_WORLD = "campus"
DEMO_SEED = 0


def run_demo(
    out_dir: str | Path,
    ckpt: Path,
    seed: int = DEMO_SEED,
    sim_preset: str = "demo",
    localize_preset: str = "default",
    progress: Progress | None = None,
) -> dict:
    """Run the whole demo into ``out_dir``; returns the summary (also in ``demo.json``)."""
    from ..loc.config import LocalizeConfig
    from ..loc.localize_run import localize
    from ..loc.map_build import build_map_database
    from ..models import load_checkpoint
    from ..preview import write_preview
    from ..sim.simulate import simulate
    from .localize_eval import evaluate_and_plot

    progress = progress or NoProgress()
    out_dir = Path(out_dir)
    dataset_dir = out_dir / "dataset"
    sim_config = load_preset("sim", sim_preset, SimConfig)
    # Only ever replace a dataset that an earlier demo wrote.
    overwrite = (dataset_dir / "sim_config.yaml").is_file()
    simulate(DEMO_WORLD, sim_config, seed, dataset_dir, overwrite=overwrite, progress=progress)
    dataset = Dataset.open(dataset_dir)

    model, model_config, _ = load_checkpoint(ckpt, "cpu")
    db = build_map_database(dataset, model, progress=progress, meta={"ckpt": str(ckpt)})
    db.save(out_dir / "map_db.npz")

    config = load_preset("localize", localize_preset, LocalizeConfig)
    rows = []
    for sequence in dataset.split("eval"):
        run_dir = localize(
            sequence,
            db,
            model,
            config,
            out_dir / "runs" / sequence.name,
            progress=progress,
            gt=sequence.poses_gt,
        )
        scores = evaluate_and_plot(run_dir, sequence.poses_gt, sequence.name)
        metrics = json.loads((run_dir / "metrics.json").read_text())
        rows.append(_summary_row(sequence.name, sequence.meta.condition, metrics, scores))
    summary = {
        "model": model_config.name,
        "ckpt": str(ckpt),
        "seed": seed,
        "traversals": rows,
        "preview": str(write_preview(dataset_dir, out_dir / "preview.png")),
    }
    (out_dir / "demo.json").write_text(json.dumps(summary, indent=1))
    return summary


def _summary_row(name: str, condition: str, metrics: dict, ev: dict) -> dict:
    return {
        "traversal": name,
        "condition": condition,
        "frames": metrics.get("n_frames"),
        "localized_fraction": _get(ev, "fused", "localized_fraction"),
        "online_localized_fraction": metrics.get("localized_fraction"),
        "vo_ape_sim3_m": _get(ev, "vo", "ape_rmse_m"),
        "fused_ape_m": _get(ev, "fused", "ape", "rmse_m"),
        "fused_online_ape_m": _get(ev, "fused_online", "ape", "rmse_m"),
        "time_to_first_fix_sec": _get(metrics, "fix", "time_to_first_fix_sec"),
        "online_heading_error_median_deg": _get(metrics, "online_heading_error", "median_deg"),
        "realtime_factor": metrics.get("realtime_factor"),
        "realtime_factor_cpu": metrics.get("realtime_factor_cpu"),
    }


def _get(d: dict, *keys: str):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d
