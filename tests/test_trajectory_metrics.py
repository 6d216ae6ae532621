import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from i3dslam.errors import DataError
from i3dslam.evaluation.trajectory_metrics import (
    ape,
    associate,
    require_shared_times,
    rpe,
    split_by_segment,
)
from i3dslam.geometry import Trajectory, write_tum

EVO_APE = Path(sys.executable).parent / "evo_ape"


def path_pair(n=300, scale=0.5, noise_m=0.05, seed=0):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.linspace(0, 100, n)
    T[:, 1, 3] = 5 * np.sin(np.linspace(0, 6, n))
    est = T.copy()
    est[:, :3, 3] = scale * T[:, :3, 3] + np.random.default_rng(seed).normal(0, noise_m, (n, 3))
    t = np.arange(n) * 0.1
    return Trajectory(t, T), Trajectory(t, est)


def evo_cli_stats(gt: Path, est: Path, *flags: str) -> dict:
    out = subprocess.run(
        [str(EVO_APE), "tum", str(gt), str(est), *flags, "--no_warnings"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    stats = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in ("rmse", "mean", "max", "median", "std"):
            stats[parts[0]] = float(parts[1])
    return stats


@pytest.mark.parametrize("alignment, flags", [("none", []), ("se3", ["-a"]), ("sim3", ["-as"])])
def test_ape_equals_evo_ape_command(tmp_path, alignment, flags):
    ref, est = path_pair()
    gt_path, est_path = write_tum(tmp_path / "gt.tum", ref), write_tum(tmp_path / "est.tum", est)
    ours = ape(ref, est, alignment)
    theirs = evo_cli_stats(gt_path, est_path, *flags)
    assert ours.rmse_m == pytest.approx(theirs["rmse"], rel=1e-4)
    assert ours.max_m == pytest.approx(theirs["max"], rel=1e-4)


def test_sim3_recovers_scale_and_rpe_is_small():
    ref, est = path_pair(scale=0.5, noise_m=0.01)
    result = ape(ref, est, "sim3")
    assert result.scale == pytest.approx(2.0, rel=1e-2) and result.rmse_m < 0.05
    assert rpe(ref, est, delta_m=10.0).mean_percent < 1.0
    assert ape(ref, est, "none").rmse_m > 10.0


def test_errors_and_segments():
    ref, est = path_pair()
    far = Trajectory(est.t_sec + 1000.0, est.T_world_cam)
    with pytest.raises(DataError, match="match the ground truth|associate"):
        ape(ref, far)
    parts = split_by_segment(est, np.repeat([0, 1, 2], 100))
    assert sorted(parts) == [0, 1, 2] and all(len(p) == 100 for p in parts.values())


def test_require_shared_times_names_the_files_only_when_nothing_matches():
    ref, est = path_pair()
    far = Trajectory(est.t_sec + 1000.0, est.T_world_cam)
    empty = Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
    require_shared_times(ref, {"est.tum": est, "far.tum": far}, "gt.tum")  # one matches
    require_shared_times(ref, {"empty.tum": empty}, "gt.tum")  # nothing to score: a note later
    with pytest.raises(DataError, match=r"gt\.tum: no timestamp .* 300 poses of far\.tum"):
        require_shared_times(ref, {"far.tum": far, "empty.tum": empty}, "gt.tum")
    ref_evo, est_evo = associate(ref, est)
    assert ref_evo.num_poses == est_evo.num_poses == len(ref)
