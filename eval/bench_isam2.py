"""Time the iSAM2 back end per keyframe on a long synthetic chain (does cost stay bounded?).

A smooth random planar walk (1 m per keyframe) is seen by a monocular-like odometry (scale
0.37, yaw drift, noise) with a position prior every ``--every`` keyframes (sigma 1 m, a
share ``--outliers`` of them gross outliers). Each keyframe costs ``add_keyframe`` +
``add_prior`` + ``update`` of ``FusionBackend``; the table gives the mean ms per keyframe
over the ``--window`` keyframes ending at each checkpoint, as process CPU time (robust to
other jobs on a shared machine; the ratio target is judged on it) and as wall time, plus the
final position error. The back end keeps ``smoother_lag_keyframes`` in iSAM2 (fixed lag).

Run: ``python eval/bench_isam2.py [--n 10000] [--every 3] [--out bench_isam2.json]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from i3dslam.backend import BackendConfig, get_backend
from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, invert_pose, make_pose


def synthetic_chain(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth ``T_world_cam`` ``[n, 4, 4]`` and VO steps ``T_prev_cur`` ``[n, 4, 4]``."""
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(np.convolve(rng.normal(0.0, 0.08, n), np.ones(15) / 15, mode="same"))
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    T_world_cam = np.stack(
        [
            make_pose(R_world_cam_from_yaw_pitch_roll(y, 0.0, 0.0), [*p, 1.6])
            for y, p in zip(yaw, xy)
        ]
    )
    steps = np.tile(np.eye(4), (n, 1, 1))
    for i in range(1, n):
        d = invert_pose(T_world_cam[i - 1]) @ T_world_cam[i]
        R_drift = Rotation.from_rotvec([0.0, -0.003, 0.0] + rng.normal(0, 0.003, 3)).as_matrix()
        steps[i] = make_pose(d[:3, :3] @ R_drift, 0.37 * (d[:3, 3] + rng.normal(0, 0.01, 3)))
    return T_world_cam, steps


def run(n: int, every: int, outlier_share: float, window: int, seed: int) -> dict:
    rng = np.random.default_rng(seed + 1)
    T_world_cam, steps = synthetic_chain(n, seed)
    backend = get_backend(BackendConfig())
    per_kf_sec, per_kf_wall_sec = np.zeros(n), np.zeros(n)
    for i in range(n):
        start, start_wall = time.process_time(), time.perf_counter()
        backend.add_keyframe(i, float(i), 0, T_prev_cur=steps[i] if i else None)
        if i % every == 0:
            p_world = T_world_cam[i, :3, 3] + rng.normal(0.0, 1.0, 3)
            if rng.random() < outlier_share:
                p_world += rng.uniform(-80.0, 80.0, 3) * [1.0, 1.0, 0.1]
            backend.add_prior(i, p_world, 1.0)
        backend.update()
        per_kf_sec[i] = time.process_time() - start
        per_kf_wall_sec[i] = time.perf_counter() - start_wall
    checkpoints = sorted({c for c in (window, 1000, 10000, n) if c <= n})

    def windowed_ms(t_sec: np.ndarray) -> dict[str, float]:
        return {str(c): 1e3 * float(t_sec[max(0, c - window) : c].mean()) for c in checkpoints}

    rows, rows_wall = windowed_ms(per_kf_sec), windowed_ms(per_kf_wall_sec)
    poses = backend.estimate()
    err_m = [np.linalg.norm(poses[k][:3, 3] - T_world_cam[k, :3, 3]) for k in poses]
    return {
        "n_keyframes": n,
        "prior_every": every,
        "outlier_share": outlier_share,
        "window": window,
        "cpu_ms_per_keyframe": rows,
        "wall_ms_per_keyframe": rows_wall,
        "ratio_last_to_first": rows[str(checkpoints[-1])] / rows[str(checkpoints[0])],
        "total_cpu_sec": float(per_kf_sec.sum()),
        "position_rmse_m": float(np.sqrt(np.mean(np.square(err_m)))),
        "stats": vars(backend.stats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10000, help="keyframes")
    parser.add_argument("--every", type=int, default=3, help="a prior every this many keyframes")
    parser.add_argument("--outliers", type=float, default=0.3, help="share of gross outliers")
    parser.add_argument("--window", type=int, default=100, help="keyframes averaged per row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args()
    result = run(args.n, args.every, args.outliers, args.window, args.seed)
    print("| keyframes | CPU ms / keyframe | wall ms / keyframe |\n|---:|---:|---:|")
    for c, ms in result["cpu_ms_per_keyframe"].items():
        print(f"| {c} | {ms:.3f} | {result['wall_ms_per_keyframe'][c]:.3f} |")
    print(
        f"\nCPU ratio last/first {result['ratio_last_to_first']:.2f}, "
        f"total CPU {result['total_cpu_sec']:.1f} s, "
        f"position RMSE {result['position_rmse_m']:.2f} m, stats {result['stats']}"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
