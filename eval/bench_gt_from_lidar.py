"""Benchmark: ``gt from-lidar`` on an eval traversal's own scans against the simulator's map.

The camera of a preset's eval traversal walks as ``simulate`` walks it (its seed, its cars and
people). A LiDAR is mounted rigidly below it where the simulator's rig puts the mapping
LiDAR (``camera_height_above_lidar_m = eye_height_m - mount_height_m``; LiDAR ``x`` along
the optical axis, ``z`` up) and scans every ``--scan-every`` frames. The scans are registered
to the simulator's map (the mapping scans at their true poses, ``sim.simulate.lidar_map``)
from a first pose ``--initial-offset`` metres and degrees off, and the camera poses at the
frame times are scored against the traversal's truth: camera APE (evo, translation, no
alignment: the map is the world), target <= 0.05 m.

    .venv/bin/python eval/bench_gt_from_lidar.py --preset configs/sim/small.yaml \\
        --frames 200 --map data/from_scans_small/reference_map.npy --out runs/gt_from_lidar
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from i3dslam.config import SimConfig, load_config
from i3dslam.geometry import make_pose

# The mapping LiDAR's axes in the camera frame: x_lidar = z_cam, y_lidar = -x_cam,
# z_lidar = -y_cam (geometry.R_world_cam_from_yaw_pitch_roll's level camera).
R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def rig_T_cam_lidar(config: SimConfig) -> np.ndarray:
    """``T_cam_lidar`` ``[4, 4]``: the LiDAR below the camera (``+y_cam`` is down)."""
    below_m = config.camera.eye_height_m - config.lidar.mount_height_m
    return make_pose(R_CAM_LIDAR, [0.0, below_m, 0.0])


def traversal_scans(
    config: SimConfig, world_name: str, seed: int, eval_index: int, frames: int, every: int
):
    """Eval traversal ``eval_index`` (its first ``frames``): the world, its camera truth
    ``T_world_cam`` and the scans ``[(t_sec, [N, 4])]`` of the rig's LiDAR at every
    ``every``-th frame and the last, through the traversal's scene."""
    from i3dslam.sim import simulate as sim
    from i3dslam.sim.dynamics import dynamic_objects_mesh
    from i3dslam.sim.lidar import get_lidar, raycasting_scene
    from i3dslam.sim.worlds import build_world

    preset = config.worlds[world_name]
    world = build_world(world_name, seed, preset.route_length_m)
    index = preset.traversals.first_index + len(preset.traversals.train) + eval_index
    frames_config = config.model_copy(update={"max_frames_per_traversal": frames})
    truth = sim.traversal_trajectory(world, index, eval_index % 2 == 1, frames_config, seed)
    dynamics = dynamic_objects_mesh(world, seed=sim.derive_seed(seed, sim._STREAM_DYNAMICS, index))
    scene = raycasting_scene([world.static_mesh, dynamics])
    lidar, rng = get_lidar(config.lidar), np.random.default_rng([seed, index])
    T_cam_lidar = rig_T_cam_lidar(config)
    scans = []
    for k in sorted({*range(0, len(truth), every), len(truth) - 1}):
        xyz = lidar.scan(scene, truth.T_world_cam[k] @ T_cam_lidar, rng)
        scans.append((float(truth.t_sec[k]), np.c_[xyz, np.full(len(xyz), np.nan, np.float32)]))
    return world, truth, scans


def offset_pose(T: np.ndarray, offset_m: float, offset_deg: float) -> np.ndarray:
    """``T`` moved ``offset_m`` along a fixed diagonal and turned ``offset_deg`` in yaw."""
    turn = Rotation.from_euler("z", offset_deg, degrees=True).as_matrix()
    return T @ make_pose(turn, offset_m * np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))


def main() -> None:
    from i3dslam.evaluation.trajectory_metrics import ape
    from i3dslam.io.lidar_gt import camera_poses, register_scans
    from i3dslam.progress import NoProgress
    from i3dslam.sim.simulate import lidar_map

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", type=Path, default=Path("configs/sim/small.yaml"))
    parser.add_argument("--world", default="campus")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-index", type=int, default=0, help="which eval traversal")
    parser.add_argument("--frames", type=int, default=200, help="the traversal's first frames")
    parser.add_argument("--scan-every", type=int, default=2, help="a scan every N frames")
    parser.add_argument(
        "--initial-offset",
        type=float,
        nargs=2,
        default=(0.5, 3.0),
        metavar=("M", "DEG"),
        help="first scan's pose this far off",
    )
    parser.add_argument(
        "--map",
        type=Path,
        default=None,
        help="the simulator's map as .npy [M, 3] (bench_map_from_scans's "
        "reference_map.npy); default: accumulated again",
    )
    parser.add_argument("--out", type=Path, required=True, help="folder of the result JSON")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    config = load_config(args.preset, SimConfig)
    start = time.perf_counter()
    world, truth, scans = traversal_scans(
        config, args.world, args.seed, args.eval_index, args.frames, args.scan_every
    )
    if args.map is not None:
        map_points = np.load(args.map)
    else:
        map_points, _ = lidar_map(world, config.lidar, args.seed, NoProgress())
    scan_sec, start = time.perf_counter() - start, time.perf_counter()
    T_cam_lidar = rig_T_cam_lidar(config)
    T_world_lidar0 = offset_pose(truth.T_world_cam[0] @ T_cam_lidar, *args.initial_offset)
    lidar = register_scans(scans, map_points, T_world_lidar0)
    est = camera_poses(lidar, truth.t_sec, T_cam_lidar)
    result = {
        "preset": str(args.preset),
        "world": args.world,
        "seed": args.seed,
        "eval_index": args.eval_index,
        "frames": len(truth),
        "scans": len(scans),
        "route_m": truth.path_length_m(),
        "initial_offset_m_deg": list(args.initial_offset),
        "scan_sec": scan_sec,
        "register_sec": time.perf_counter() - start,
        "camera_ape_m": ape(truth, est, "none").as_dict(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    name = f"gt_from_lidar_{args.world}_{args.preset.stem}_eval{args.eval_index}.json"
    (args.out / name).write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
