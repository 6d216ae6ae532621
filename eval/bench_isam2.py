"""Time the iSAM2 back end per keyframe on a long synthetic chain (does cost stay bounded?).

A smooth random planar walk (1 m per keyframe) is seen by a monocular-like odometry (scale
0.37, yaw drift, noise) with a position prior every ``--every`` keyframes (sigma 1 m, a
share ``--outliers`` of them gross outliers). Each keyframe costs ``add_keyframe`` +
``add_prior`` + ``update`` of ``FusionBackend``; the back end keeps
``smoother_lag_keyframes`` in iSAM2 (fixed lag).

Timing that can be believed on a shared machine: each of ``--repeats`` passes over the same
chain times windows of ``--window`` consecutive updates (default 500: 0.2-2 s of CPU, long
enough for the clock, and every 10th update's relinearization is averaged in) starting at
keyframes ``--at`` (default 100 and 1000) and at the chain's end. A window's cost is its mean
ms per update as process CPU time (less disturbed by other jobs; the ratio target is judged
on it) and wall time; ``best`` is the lowest mean over its sub-windows of 100 updates
(``timeit``'s minimum). The table gives, per window, the median over repeats and the range;
the end-to-first ratio is taken per repeat and reported as median, quartiles and range,
next to the 1-minute load average before each repeat.

Run: ``nice -n 0 python eval/bench_isam2.py [--n 10000] [--repeats 5] [--out bench.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from i3dslam.backend import BackendConfig, get_backend
from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, invert_pose, make_pose

SUB_WINDOW = 100  # updates per sub-window of a timed window (10 relinearizations each)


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


def run(n: int, every: int, outlier_share: float, seed: int) -> dict:
    """One pass over the chain: CPU and wall seconds ``[n]`` of each keyframe's update."""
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
    poses = backend.estimate()
    err_m = [np.linalg.norm(poses[k][:3, 3] - T_world_cam[k, :3, 3]) for k in poses]
    return {
        "cpu_sec": per_kf_sec,
        "wall_sec": per_kf_wall_sec,
        "position_rmse_m": float(np.sqrt(np.mean(np.square(err_m)))),
        "stats": vars(backend.stats),
    }


def window_starts(n: int, window: int, at: list[int]) -> list[int]:
    """First keyframe of each timed window: ``at`` that fit, and the chain's last window."""
    if window > n:
        raise SystemExit(f"--window {window} is longer than the chain (--n {n})")
    return sorted({a for a in at if a + window <= n} | {n - window})


def windowed(
    per_kf_sec: np.ndarray, starts: list[int], window: int, sub: int = SUB_WINDOW
) -> dict[str, dict]:
    """Per window ``[start, start + window)``: ``mean_ms`` per update (relinearizations,
    every ``relinearize_skip``-th update, included), ``best_ms``: the lowest mean over its
    consecutive sub-windows of ``sub`` updates (``timeit``'s minimum: the cost least
    disturbed by other jobs, each sub-window still holding its relinearizations), and the
    median update's ms."""
    rows = {}
    for s in starts:
        part = 1e3 * per_kf_sec[s : s + window]
        n_sub = max(1, len(part) // sub)
        best = min(float(c.mean()) for c in np.array_split(part[: n_sub * sub], n_sub))
        rows[str(s)] = {
            "mean_ms": float(part.mean()),
            "best_ms": best,
            "median_ms": float(np.median(part)),
        }
    return rows


def spread(values: list[float]) -> dict[str, float]:
    """Median, quartiles and range over repeats."""
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {
        "median": float(med),
        "q1": float(q1),
        "q3": float(q3),
        "min": float(min(values)),
        "max": float(max(values)),
        "values": [float(v) for v in values],
    }


def bench(
    n: int, every: int, outliers: float, window: int, at: list[int], repeats: int, seed: int
) -> dict:
    """``repeats`` passes over the same chain; per window the median over repeats of its mean
    CPU ms per update, and the last-to-first window ratio per repeat with its spread."""
    starts = window_starts(n, window, at)
    passes = []
    for r in range(repeats):
        load_before = os.getloadavg()[0]
        result = run(n, every, outliers, seed)
        cpu = windowed(result["cpu_sec"], starts, window)
        wall = windowed(result["wall_sec"], starts, window)
        first, last = str(starts[0]), str(starts[-1])
        passes.append(
            {
                "cpu": cpu,
                "wall": wall,
                "ratio_cpu": cpu[last]["mean_ms"] / cpu[first]["mean_ms"],
                "ratio_cpu_best": cpu[last]["best_ms"] / cpu[first]["best_ms"],
                "ratio_wall": wall[last]["mean_ms"] / wall[first]["mean_ms"],
                "total_cpu_sec": float(result["cpu_sec"].sum()),
                "position_rmse_m": result["position_rmse_m"],
                "stats": result["stats"],
                "load_average_1min": [load_before, os.getloadavg()[0]],
            }
        )
        print(
            f"repeat {r + 1}/{repeats}: CPU ratio {passes[-1]['ratio_cpu']:.2f} (best "
            f"sub-windows {passes[-1]['ratio_cpu_best']:.2f}), wall ratio "
            f"{passes[-1]['ratio_wall']:.2f}, load {load_before:.1f}",
            flush=True,
        )
    windows = {
        str(s): {
            "cpu": spread([p["cpu"][str(s)]["mean_ms"] for p in passes]),
            "cpu_best": spread([p["cpu"][str(s)]["best_ms"] for p in passes]),
            "wall": spread([p["wall"][str(s)]["mean_ms"] for p in passes]),
        }
        for s in starts
    }
    return {
        "n_keyframes": n,
        "prior_every": every,
        "outlier_share": outliers,
        "window": window,
        "repeats": repeats,
        "window_starts": starts,
        "ms_per_update": windows,
        "ratio_cpu": spread([p["ratio_cpu"] for p in passes]),
        "ratio_cpu_best": spread([p["ratio_cpu_best"] for p in passes]),
        "ratio_wall": spread([p["ratio_wall"] for p in passes]),
        "load_average_1min": [p["load_average_1min"] for p in passes],
        "cpu_count": os.cpu_count(),
        "passes": passes,
    }


def markdown(result: dict) -> str:
    w = result["window"]
    lines = [
        f"| keyframes | CPU ms / update (median of {result['repeats']} [min, max]) | "
        f"CPU, best {SUB_WINDOW} | wall ms / update |",
        "|---|---:|---:|---:|",
    ]
    for s, row in result["ms_per_update"].items():
        cells = [f"{c['median']:.3f} [{c['min']:.3f}, {c['max']:.3f}]" for c in row.values()]
        lines.append(f"| {s}-{int(s) + w - 1} | " + " | ".join(cells) + " |")
    r, rb, rw = result["ratio_cpu"], result["ratio_cpu_best"], result["ratio_wall"]
    loads = [v for pair in result["load_average_1min"] for v in pair]
    first, last = result["window_starts"][0], result["window_starts"][-1]
    lines += [
        "",
        f"last / first window ({last}- vs {first}-, {w} updates each), CPU: median "
        f"{r['median']:.2f}x, IQR {r['q1']:.2f}-{r['q3']:.2f}, range {r['min']:.2f}-"
        f"{r['max']:.2f} over {result['repeats']} repeats; best {SUB_WINDOW}-update "
        f"sub-windows: median {rb['median']:.2f}x, range {rb['min']:.2f}-{rb['max']:.2f}; "
        f"wall: median {rw['median']:.2f}x "
        f"(range {rw['min']:.2f}-{rw['max']:.2f}); 1-min load average "
        f"{min(loads):.1f}-{max(loads):.1f} on {result['cpu_count']} CPUs",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10000, help="keyframes")
    parser.add_argument("--every", type=int, default=3, help="a prior every this many keyframes")
    parser.add_argument("--outliers", type=float, default=0.3, help="share of gross outliers")
    parser.add_argument("--window", type=int, default=500, help="updates per timed window")
    parser.add_argument(
        "--at",
        type=int,
        nargs="*",
        default=[100, 1000],
        help="first keyframe of each timed window (the last one is added)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="passes over the chain")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args()
    if args.repeats < 1 or args.window < 1:
        parser.error("--repeats and --window must be positive")
    result = bench(args.n, args.every, args.outliers, args.window, args.at, args.repeats, args.seed)
    print(markdown(result))
    rmse = [p["position_rmse_m"] for p in result["passes"]]
    print(f"position RMSE {min(rmse):.2f}-{max(rmse):.2f} m, stats {result['passes'][-1]['stats']}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
