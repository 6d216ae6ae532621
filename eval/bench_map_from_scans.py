"""Benchmark: ``map from-scans`` on the simulator's own mapping scans.

The mapping traversal of a preset's world (route, LiDAR, cars and people exactly as
``simulate`` drives them) is scanned into a ``scans/`` folder, the simulator's map is
accumulated from the same route, and ``map from-scans`` (kiss-icp + ground planes in gtsam,
loops, ``--refine-rounds`` of each scan against the previous ones) runs over the scans.
Scored in the world frame, once through the first scan's true pose (the map frame of
``map from-scans``) and once after an SE(3) fit of the trajectory:

* LiDAR trajectory APE (evo, translation), target <= 0.10 m;
* median distance of each map point to the nearest point of the simulator's ``map.pcd``
  (open3d), target <= 5 cm.

``--spacing M`` scans every M metres instead of the preset's ``lidar.scan_spacing_m`` (a real
rig scans at 10 Hz: 0.1 m at walking speed), for the reference map too. ``--reuse`` takes
the scans, the reference map and the true poses a previous run left in ``--work``.

    .venv/bin/python eval/bench_map_from_scans.py --preset configs/sim/small.yaml \\
        --work data/from_scans_small --out runs/from_scans_small
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from i3dslam.config import SimConfig, load_config
from i3dslam.geometry import Trajectory, read_tum, transform_points, write_tum
from i3dslam.io.lidar_odometry import LidarOdometryConfig, map_from_scans
from i3dslam.io.scans import ScanFolder, ScanWriter, folder_scans
from i3dslam.map_io import read_map_pcd


def write_mapping_scans(config: SimConfig, world_name: str, seed: int, spacing_m, out: Path):
    """The simulator's mapping scans (every ``spacing_m``) -> ``out/scans``; returns the map
    ``simulate`` accumulates from the same scans at their true poses ``[M, 3]`` and those
    poses ``T_world_lidar``."""
    from i3dslam.progress import NoProgress
    from i3dslam.sim.dynamics import dynamic_objects_mesh
    from i3dslam.sim.lidar import get_lidar, raycasting_scene
    from i3dslam.sim.simulate import _STREAM_MAPPING_DYNAMICS, derive_seed, lidar_map
    from i3dslam.sim.trajectory import mapping_trajectory
    from i3dslam.sim.worlds import build_world

    world = build_world(world_name, seed, config.worlds[world_name].route_length_m)
    lidar_cfg = config.lidar.model_copy(
        update={"scan_spacing_m": spacing_m or config.lidar.scan_spacing_m}
    )
    map_points, _ = lidar_map(world, lidar_cfg, seed, NoProgress())
    traj = mapping_trajectory(world, lidar_cfg.mount_height_m, lidar_cfg.scan_spacing_m, seed)
    dynamics = dynamic_objects_mesh(world, seed=derive_seed(seed, _STREAM_MAPPING_DYNAMICS))
    scene = raycasting_scene([world.static_mesh, dynamics])
    lidar, rng = get_lidar(lidar_cfg), np.random.default_rng(seed)  # the map's noise draws
    writer = ScanWriter(out / "scans")
    for t_sec, T_world_lidar in zip(traj.t_sec, traj.T_world_cam):
        xyz = lidar.scan(scene, T_world_lidar, rng)
        writer.write(t_sec, np.concatenate([xyz, np.full((len(xyz), 1), np.nan, np.float32)], 1))
    writer.finish()
    np.save(out / "reference_map.npy", map_points)
    write_tum(out / "truth.tum", traj)
    return map_points, traj


def _map_distances_m(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    import open3d as o3d

    def cloud(p):
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p.astype(np.float64)))

    return np.asarray(cloud(points).compute_point_cloud_distance(cloud(reference)))


def score(truth: Trajectory, est_dir: Path, map_points: np.ndarray) -> dict:
    """APE and map distances of ``est_dir/map`` (first scan's frame) against the truth, once
    through the first scan's true pose and once SE(3)-aligned (Umeyama, as ``evo_ape -a``)."""
    from evo.core.geometry import umeyama_alignment

    from i3dslam.evaluation.trajectory_metrics import ape
    from i3dslam.geometry import make_pose

    est = read_tum(est_dir / "map" / "lidar_poses.tum")
    ours = read_map_pcd(est_dir / "map" / "map.pcd").astype(np.float64)
    R, t, _ = umeyama_alignment(est.positions_xyz.T, truth.positions_xyz.T, False)
    result = {"map_points": len(ours)}
    for name, T_world_map in (("first_pose", truth.T_world_cam[0]), ("se3", make_pose(R, t))):
        est_world = Trajectory(est.t_sec, T_world_map @ est.T_world_cam)
        dist_m = _map_distances_m(transform_points(T_world_map, ours), map_points)
        result[name] = {
            "ape_m": ape(truth, est_world, "none").as_dict(),
            "cloud_to_cloud_median_m": float(np.median(dist_m)),
            "cloud_to_cloud_p90_m": float(np.percentile(dist_m, 90)),
        }
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", type=Path, default=Path("configs/sim/small.yaml"))
    parser.add_argument("--world", default="campus")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--spacing", type=float, default=None, help="scan spacing (m)")
    parser.add_argument("--no-ground", action="store_true", help="kiss-icp on whole scans")
    parser.add_argument("--icp-voxel", type=float, default=None, help="kiss-icp voxel (m)")
    parser.add_argument("--no-relock", action="store_true", help="kiss-icp's own steps only")
    parser.add_argument("--no-loops", action="store_true", help="no loop closure")
    parser.add_argument(
        "--refine-rounds", type=int, default=None, help="scans refined against the map"
    )
    parser.add_argument("--reuse", action="store_true", help="scans of a previous run")
    parser.add_argument("--work", type=Path, required=True, help="scratch folder (scans, map)")
    parser.add_argument("--out", type=Path, required=True, help="folder of the result JSON")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    config = load_config(args.preset, SimConfig)
    args.work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if args.reuse:
        map_points, truth = (
            np.load(args.work / "reference_map.npy"),
            read_tum(args.work / "truth.tum"),
        )
    else:
        map_points, truth = write_mapping_scans(
            config, args.world, args.seed, args.spacing, args.work
        )
    scan_sec = time.perf_counter() - start
    folder = ScanFolder.open(args.work / "scans")
    odometry = LidarOdometryConfig(
        map_voxel_m=config.lidar.voxel_size_m,
        max_range_m=config.lidar.max_range_m,
        icp_voxel_m=args.icp_voxel,
        **({"ground": None} if args.no_ground else {}),
        **({"relock": None} if args.no_relock else {}),
        **({"loops": None} if args.no_loops else {}),
        **({} if args.refine_rounds is None else {"refine_rounds": args.refine_rounds}),
    )
    load, start, cpu_start = os.getloadavg()[0], time.perf_counter(), time.process_time()
    map_from_scans(folder_scans(folder), len(folder), args.work / "ds", odometry)
    result = {
        "preset": str(args.preset),
        "world": args.world,
        "seed": args.seed,
        "scans": len(folder),
        "route_m": truth.path_length_m(),
        "ground_planes": not args.no_ground,
        "icp_voxel_m": args.icp_voxel,
        "relock": not args.no_relock,
        "loops": not args.no_loops,
        "refine_rounds": odometry.refine_rounds,
        "scan_sec": scan_sec,
        "from_scans_sec": time.perf_counter() - start,
        "from_scans_cpu_sec": time.process_time() - cpu_start,
        "load_avg_1min": load,
        **score(truth, args.work / "ds", map_points),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    flags = "".join(f"_no-{k}" for k in ("ground", "relock", "loops") if getattr(args, f"no_{k}"))
    flags += f"_refine{odometry.refine_rounds}"
    name = f"from_scans_{args.world}_{args.preset.stem}_{args.spacing}_{args.icp_voxel}{flags}.json"
    (args.out / name).write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
