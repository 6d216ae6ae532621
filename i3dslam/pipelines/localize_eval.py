"""Scoring of a localization run folder after ``loc.localize_run.localize`` wrote it.

``evaluate_and_plot(run_dir, gt)`` is what ``i3dslam localize`` and the demo run after a
localization with ground truth: it stores the ground truth as ``poses_gt.tum`` in the run
folder, scores it (``evaluation.run_eval.evaluate_run``: ``eval.json``) and draws
``trajectory_top.png`` and ``ape_colormap.png`` (``evaluation.plots``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..evaluation.plots import plot_ape_colormap, plot_trajectory_top
from ..evaluation.run_eval import MAX_DIFF_SEC, evaluate_run, position_errors_m, sim3_aligned
from ..evaluation.trajectory_metrics import split_by_segment
from ..geometry import Trajectory, read_tum, write_tum
from ..vo.results import read_vo_trajectory


def evaluate_and_plot(run_dir: str | Path, gt: Trajectory, title: str) -> dict:
    """Score the run folder ``run_dir`` against ``gt`` (``T_world_cam``, map frame) and draw
    its plots (titled ``title``); returns ``evaluate_run``'s result."""
    run_dir = Path(run_dir)
    write_tum(run_dir / "poses_gt.tum", gt)
    result = evaluate_run(run_dir, run_dir / "poses_gt.tum")
    fused = _read_tum_or_empty(run_dir / "fused.tum")
    vo_aligned = []
    if (run_dir / "vo.tum").read_text().strip():
        traj_vo, segment_ids = read_vo_trajectory(run_dir)
        for seg in split_by_segment(traj_vo, segment_ids).values():
            aligned = sim3_aligned(gt, seg)
            if aligned is not None:
                vo_aligned.append(aligned)
    plot_trajectory_top(run_dir / "trajectory_top.png", gt, fused, vo_aligned, title=title)
    errors = position_errors_m(gt, fused, MAX_DIFF_SEC) if len(fused) else None
    plot_ape_colormap(
        run_dir / "ape_colormap.png",
        gt,
        fused,
        errors,
        title=f"{title}: fused position error (no alignment)",
    )
    return result


def _read_tum_or_empty(path: Path) -> Trajectory:
    if path.read_text().strip():
        return read_tum(path)
    return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
