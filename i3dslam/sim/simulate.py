"""``simulate``: one procedural world -> one dataset folder (map + camera traversals).

The recipe: build the world from the seed, drive the VLP-16-like LiDAR along the mapping
traversal and accumulate ``map/map.pcd``, then render every camera traversal of the preset
(train split first, then eval), each under its condition with its own layout of cars and
people. Every random stream is derived from the dataset seed, so the same seed and preset
give the same bytes; rendering is spread over ``config.workers`` processes.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import shutil
from pathlib import Path

import numpy as np

from ..config import LidarConfig, SimConfig, WorldName, save_config
from ..dataset import CameraMeta, DatasetWriter, RigMeta, SequenceMeta, SequenceWriter
from ..errors import ConfigError, DataError, SimulationError
from ..geometry import Trajectory
from ..progress import NoProgress, Progress
from .conditions import get_condition
from .dynamics import dynamic_objects_mesh
from .lidar import accumulate_map, get_lidar, raycasting_scene
from .render import EquirectRenderer
from .trajectory import camera_trajectory, mapping_trajectory
from .world import World
from .worlds import build_world

log = logging.getLogger(__name__)

# Independent random streams derived from the dataset seed.
_STREAM_MAPPING_DYNAMICS, _STREAM_TRAVERSAL, _STREAM_DYNAMICS, _STREAM_RENDER = 1, 2, 3, 4


def derive_seed(seed: int, stream: int, index: int = 0) -> int:
    """A 31-bit seed for one random stream, independent of the others."""
    return int(np.random.SeedSequence([seed, stream, index]).generate_state(1)[0] >> 1)


def check_plan(world_name: str, config: SimConfig) -> None:
    """Fail early, before anything is written, on conditions that do not fit the world."""
    if world_name not in config.worlds:
        raise ConfigError(
            f"the sim preset has no settings for world '{world_name}' "
            f"(it has: {', '.join(config.worlds)})"
        )
    indoor = world_name == "multistory"
    plan = config.worlds[world_name].traversals
    for name in [*plan.train, *plan.eval]:
        condition = get_condition(name)
        if condition.indoor != indoor:
            where = "indoor" if indoor else "outdoor"
            raise SimulationError(
                f"condition '{name}' cannot be used in the {where} world '{world_name}'"
            )


def _prepare_output(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists() and any(out_dir.iterdir()):
        if not overwrite:
            raise DataError(f"{out_dir}: exists and is not empty (pass --overwrite to replace it)")
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)


def lidar_map(
    world: World, lidar_cfg: LidarConfig, seed: int, progress: Progress
) -> tuple[np.ndarray, Trajectory]:
    """Mapping traversal with the LiDAR (its own cars and people) -> map points ``[N, 3]``
    (world, voxel-downsampled) and the LiDAR poses ``T_world_lidar``."""
    T_world_lidar = mapping_trajectory(
        world, lidar_cfg.mount_height_m, lidar_cfg.scan_spacing_m, seed=seed
    )
    dynamics = dynamic_objects_mesh(world, seed=derive_seed(seed, _STREAM_MAPPING_DYNAMICS))
    scene = raycasting_scene([world.static_mesh, dynamics])
    advance = progress.task("LiDAR mapping", len(T_world_lidar))
    points = accumulate_map(
        scene,
        T_world_lidar.T_world_cam,
        get_lidar(lidar_cfg),
        voxel_size_m=lidar_cfg.voxel_size_m,
        seed=seed,
        progress=advance,
    )
    log.info("map: %d scans -> %d points", len(T_world_lidar), len(points))
    return points, T_world_lidar


def build_map(
    world: World, config: SimConfig, seed: int, writer: DatasetWriter, progress: Progress
) -> Path:
    """Mapping traversal with the LiDAR -> ``map/map.pcd`` and ``map/lidar_poses.tum``."""
    points, T_world_lidar = lidar_map(world, config.lidar, seed, progress)
    rig = RigMeta(
        camera_height_above_lidar_m=config.camera.eye_height_m - config.lidar.mount_height_m
    )
    return writer.write_map(points, T_world_lidar, rig)


# Per-process state of render workers (set by _init_worker).
_worker: tuple[EquirectRenderer, SequenceWriter, np.ndarray] | None = None


def _init_worker(renderer_kwargs: dict, writer: SequenceWriter, T_world_cam: np.ndarray) -> None:
    global _worker
    _worker = (EquirectRenderer(**renderer_kwargs), writer, T_world_cam)


def _render_frame(index: int) -> int:
    renderer, writer, T_world_cam = _worker
    writer.write_image(index, renderer.render(T_world_cam[index], index))
    return index


def traversal_trajectory(
    world: World, traversal_index: int, reverse: bool, config: SimConfig, seed: int
) -> Trajectory:
    """The camera's ``T_world_cam`` of traversal ``traversal_index``, as it is rendered."""
    cam = config.camera
    return camera_trajectory(
        world,
        rate_hz=cam.rate_hz,
        speed_mps=cam.speed_mps,
        eye_height_m=cam.eye_height_m,
        roll_pitch_jitter_deg=cam.roll_pitch_jitter_deg,
        casual_yaw_deg=cam.casual_yaw_deg,
        lateral_offset_m=cam.lateral_offset_m,
        reverse=reverse,
        seed=derive_seed(seed, _STREAM_TRAVERSAL, traversal_index),
        max_frames=config.max_frames_per_traversal,
    )


def render_traversal(
    world: World,
    condition_name: str,
    traversal_index: int,
    reverse: bool,
    config: SimConfig,
    seed: int,
    writer: SequenceWriter,
    progress: Progress,
) -> Trajectory:
    """Render one camera traversal into ``writer``; returns its ground-truth trajectory."""
    cam = config.camera
    traj = traversal_trajectory(world, traversal_index, reverse, config, seed)
    renderer_kwargs = dict(
        static_mesh=world.static_mesh,
        condition=get_condition(condition_name),
        width=cam.width,
        height=cam.height,
        seed=derive_seed(seed, _STREAM_RENDER, traversal_index),
        lamps_xyz=world.lamps_xyz,
        dynamic_mesh=dynamic_objects_mesh(
            world, seed=derive_seed(seed, _STREAM_DYNAMICS, traversal_index)
        ),
        floor_height_m=world.floor_height_m,
        material_tint=world.material_tint,
    )
    advance = progress.task(f"render {writer.root.name}", len(traj))
    workers = min(config.workers, len(traj))
    # One thread per frame when processes share the cores: same bytes, less contention.
    renderer_kwargs["threads"] = 1 if workers > 1 else 0
    if workers <= 1:
        _init_worker(renderer_kwargs, writer, traj.T_world_cam)
        for i in range(len(traj)):
            _render_frame(i)
            advance(1)
    else:
        # spawn, not fork: the parent already runs open3d's thread pool.
        ctx = mp.get_context("spawn")
        init_args = (renderer_kwargs, writer, traj.T_world_cam)
        with ctx.Pool(workers, initializer=_init_worker, initargs=init_args) as pool:
            for _ in pool.imap_unordered(_render_frame, range(len(traj)), chunksize=4):
                advance(1)
            # Let the workers exit on their own: the pool's exit would SIGTERM them, and
            # pycolmap's signal handler (imported with the package) prints a stack trace.
            pool.close()
            pool.join()
    return traj


def simulate(
    world_name: WorldName,
    config: SimConfig,
    seed: int,
    out_dir: str | Path,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> Path:
    """Simulate ``world_name`` under ``config`` into ``out_dir``; returns ``out_dir``."""
    progress = progress or NoProgress()
    out_dir = Path(out_dir)
    check_plan(world_name, config)
    _prepare_output(out_dir, overwrite)
    preset = config.worlds[world_name]
    world = build_world(world_name, seed, preset.route_length_m)
    log.info(
        "world %s: %d triangles, route %.0f m",
        world_name,
        world.static_mesh.n_triangles,
        world.route_length_m(),
    )
    writer = DatasetWriter(out_dir)
    build_map(world, config, seed, writer, progress)

    names: dict[str, list[str]] = {"train": [], "eval": []}
    traversal_index = preset.traversals.first_index
    for split in ("train", "eval"):
        for k, condition_name in enumerate(getattr(preset.traversals, split)):
            name = f"{split}_{k:02d}_{condition_name}"
            reverse = k % 2 == 1
            traversal_seed = derive_seed(seed, _STREAM_TRAVERSAL, traversal_index)
            meta = SequenceMeta(
                world=world_name,
                condition=condition_name,
                camera=CameraMeta(
                    width=config.camera.width,
                    height=config.camera.height,
                    rate_hz=config.camera.rate_hz,
                ),
                seed=traversal_seed,
                notes={
                    "dataset_seed": seed,
                    "traversal_index": traversal_index,
                    "reverse": reverse,
                    "split": split,
                },
            )
            seq_writer = writer.sequence(name, meta, config.png_compression)
            traj = render_traversal(
                world, condition_name, traversal_index, reverse, config, seed, seq_writer, progress
            )
            seq_writer.finish(traj)
            names[split].append(name)
            traversal_index += 1
    writer.write_splits(names["train"], names["eval"])
    save_config(config, out_dir / "sim_config.yaml")
    return out_dir
