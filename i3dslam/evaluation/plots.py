"""Plots of a localization run (matplotlib's Agg canvas: no display, no global state).

``plot_trajectory_top``: top view of ground truth, Sim(3)-aligned VO segments and the fused
map-frame track. ``plot_ape_colormap``: the fused track coloured by its position error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import Trajectory


def _figure(size=(7.0, 6.0)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=110)
    FigureCanvasAgg(fig)
    return fig


def plot_trajectory_top(
    path: str | Path,
    traj_gt: Trajectory,
    traj_fused: Trajectory | None,
    vo_aligned: list[Trajectory] = (),
    title: str = "",
) -> Path:
    """Top view (x, y in metres): ground truth, each aligned VO segment, fused poses."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    gt = traj_gt.positions_xyz
    ax.plot(gt[:, 0], gt[:, 1], color="0.3", lw=2.0, label="ground truth")
    for i, seg in enumerate(vo_aligned):
        p = seg.positions_xyz
        label = "VO (Sim(3) aligned per segment)" if i == 0 else None
        ax.plot(p[:, 0], p[:, 1], color="tab:orange", lw=1.0, ls="--", label=label)
    if traj_fused is not None and len(traj_fused):
        p = traj_fused.positions_xyz
        ax.plot(p[:, 0], p[:, 1], ".", color="tab:blue", ms=2.5, label="fused (no alignment)")
    ax.plot(gt[:1, 0], gt[:1, 1], "o", color="k", ms=5, label="start")
    _finish(ax, title or "trajectory, top view")
    fig.savefig(path)
    return Path(path)


def plot_ape_colormap(
    path: str | Path,
    traj_gt: Trajectory,
    traj_fused: Trajectory | None,
    errors_m: np.ndarray | None,
    title: str = "",
) -> Path:
    """Top view of the fused poses coloured by position error ``errors_m`` ``[N]`` (m)."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    gt = traj_gt.positions_xyz
    ax.plot(gt[:, 0], gt[:, 1], color="0.75", lw=2.0, label="ground truth")
    if traj_fused is not None and len(traj_fused) and errors_m is not None:
        p = traj_fused.positions_xyz
        ok = np.isfinite(errors_m)
        vmax = float(np.nanpercentile(errors_m, 95)) if ok.any() else 1.0
        sc = ax.scatter(
            p[ok, 0], p[ok, 1], c=errors_m[ok], s=6, cmap="viridis", vmin=0.0, vmax=max(vmax, 1e-3)
        )
        fig.colorbar(sc, ax=ax, label="position error (m)")
    else:
        ax.text(0.5, 0.5, "no localized poses", transform=ax.transAxes, ha="center")
    _finish(ax, title or "fused position error (APE, no alignment)")
    fig.savefig(path)
    return Path(path)


def _finish(ax, title: str) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
