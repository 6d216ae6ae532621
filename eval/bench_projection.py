"""Time 64x64 range projections on random maps of 100k / 1M / 3M points.

Maps are uniform random points over 500 m x 500 m (z in [0, 20] m), float32, as read from a
``map.pcd``; poses are level cameras at 1.6 m at random places inside the map, max range
30 m. Prints ms per call for ``range_projection`` (crops the whole map every call) and for
``MapProjector.project`` (xy grid index built once; build time printed too).

Run: ``python eval/bench_projection.py [--calls 50] [--sizes 100000,1000000,3000000]``.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import numpy as np

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, make_pose
from i3dslam.projection import MapProjector, range_projection


def random_map(n_points: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform points ``[n_points, 3]`` float32 over 500 m x 500 m x 20 m (world)."""
    xy = rng.uniform(0.0, 500.0, size=(n_points, 2))
    z = rng.uniform(0.0, 20.0, size=(n_points, 1))
    return np.concatenate([xy, z], axis=1).astype(np.float32)


def random_poses(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Level camera poses ``[4, 4]`` at 1.6 m, random heading, inside the map."""
    return [
        make_pose(
            R_world_cam_from_yaw_pitch_roll(rng.uniform(-np.pi, np.pi), 0.0, 0.0),
            np.array([*rng.uniform(30.0, 470.0, size=2), 1.6]),
        )
        for _ in range(n)
    ]


def time_ms(fn, poses: list[np.ndarray]) -> float:
    fn(poses[0])  # warm-up
    start = time.perf_counter()
    for T_world_cam in poses:
        fn(T_world_cam)
    return (time.perf_counter() - start) / len(poses) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=50, help="projections per map size")
    parser.add_argument(
        "--sizes", default="100000,1000000,3000000", help="map sizes, comma-separated"
    )
    parser.add_argument("--max-range-m", type=float, default=30.0)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(
        f"{'points':>10} {'in range':>9} {'range_projection':>17} {'MapProjector':>13} {'build':>8}"
    )
    for n_points in (int(s) for s in args.sizes.split(",")):
        map_points = random_map(n_points, rng)
        poses = random_poses(args.calls, rng)
        start = time.perf_counter()
        projector = MapProjector(map_points)
        build_ms = (time.perf_counter() - start) * 1e3
        ms_plain = time_ms(
            partial(range_projection, map_points, max_range_m=args.max_range_m), poses
        )
        ms_grid = time_ms(partial(projector.project, max_range_m=args.max_range_m), poses)
        in_range = np.mean(
            [len(projector.candidates(T[:3, 3], args.max_range_m)) for T in poses[:10]]
        )
        print(
            f"{n_points:>10} {in_range:>9.0f} {ms_plain:>14.2f} ms {ms_grid:>10.2f} ms "
            f"{build_ms:>5.0f} ms"
        )


if __name__ == "__main__":
    main()
