"""``simulate_samples``: one procedural world -> one ``.npz`` of training samples.

The recipe of ``simulate`` without the frames: build the world from the seed (varied by
``sim/variety.py`` when enabled), accumulate its LiDAR map exactly as ``simulate`` does (so
that the map domain is the one users' maps have), then walk the route once per condition
(alternating direction, each traversal with its own cars and people, white balance,
exposure, camera height and tilt) and render only the frames about every
``data.sample_spacing_m``, directly at ``camera.width x camera.height`` (e.g. 384x192:
a 30 deg rotation is 32 whole columns, and area-averaged to 64x64 it agrees with a
1024x512 render). Each sample then gets its ``R`` yaw rotations of the image input and of
the map range projection exactly as ``train.tuples.sequence_samples`` makes them from a
dataset's frames.

The file holds the arrays of ``TrainingSamples.save`` (``images [S, R, 3, N, N]`` uint8,
``ranges [S, R, 1, N, N]`` float16, ``positions_xyz [S, 3]`` in the world's own frame,
``sequence_index``, ``frame_index``, ``condition``, ``rotations_deg``, ``names``, ``key``)
plus ``meta`` (json: world, seed, split, conditions, camera heights and tilts, generator
version). It is written atomically; an existing file with the same key is kept.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from ..geometry import Trajectory
from ..loc.map_keyframes import spaced_frame_indices
from ..progress import NoProgress, Progress
from ..train.tuples import TrainingSamples, sequence_samples
from .compiled_projection import CompiledMapProjector
from .conditions import get_condition
from .dynamics import dynamic_objects_mesh
from .render import EquirectRenderer
from .samples_config import SamplesConfig, Split
from .simulate import derive_seed, lidar_map
from .trajectory import camera_trajectory
from .variety import TraversalLook, draw_look, draw_style
from .world import World
from .worlds import build_world

log = logging.getLogger(__name__)

GENERATOR_VERSION = 1
# Random streams of the sample traversals (independent of ``simulate``'s).
_STREAM_TRAVERSAL, _STREAM_DYNAMICS, _STREAM_RENDER = 21, 22, 23


class RenderedTraversal:
    """A traversal whose frames are rendered on demand: the ``poses_gt`` and
    ``load_image`` that ``sequence_samples`` reads from a dataset sequence."""

    def __init__(self, poses_gt: Trajectory, renderer: EquirectRenderer) -> None:
        self.poses_gt = poses_gt
        self.renderer = renderer

    def load_image(self, index: int) -> np.ndarray:
        """Frame ``index`` as ``[H, W, 3]`` uint8 RGB."""
        return self.renderer.render(self.poses_gt.T_world_cam[index], index)


def tilted(traj: Trajectory, pitch_deg: float, roll_deg: float) -> Trajectory:
    """The trajectory with every camera turned by a fixed pitch (about camera ``x``) and
    roll (about camera ``z``, the viewing axis)."""
    R_cam_tilt = Rotation.from_euler("XZ", [pitch_deg, roll_deg], degrees=True).as_matrix()
    T = traj.T_world_cam.copy()
    T[:, :3, :3] = T[:, :3, :3] @ R_cam_tilt
    return Trajectory(traj.t_sec, T)


def sample_traversal(
    world: World,
    condition_name: str,
    index: int,
    look: TraversalLook,
    config: SamplesConfig,
    seed: int,
) -> RenderedTraversal:
    """Traversal ``index`` of ``world`` under a condition, with its look (height, tilt,
    exposure), its own cars and people and its own render seed; frames render lazily."""
    cam = config.camera
    traj = camera_trajectory(
        world,
        rate_hz=cam.rate_hz,
        speed_mps=cam.speed_mps,
        eye_height_m=look.eye_height_m,
        roll_pitch_jitter_deg=cam.roll_pitch_jitter_deg,
        casual_yaw_deg=cam.casual_yaw_deg,
        lateral_offset_m=cam.lateral_offset_m,
        reverse=index % 2 == 1,
        seed=derive_seed(seed, _STREAM_TRAVERSAL, index),
    )
    condition = get_condition(condition_name)
    condition = dataclasses.replace(condition, exposure=condition.exposure * look.exposure_factor)
    renderer = EquirectRenderer(
        world.static_mesh,
        condition,
        cam.width,
        cam.height,
        seed=derive_seed(seed, _STREAM_RENDER, index),
        lamps_xyz=world.lamps_xyz,
        dynamic_mesh=dynamic_objects_mesh(world, seed=derive_seed(seed, _STREAM_DYNAMICS, index)),
        floor_height_m=world.floor_height_m,
        threads=config.threads,
        material_tint=world.material_tint,
    )
    return RenderedTraversal(tilted(traj, look.pitch_deg, look.roll_deg), renderer)


def samples_key(world_name: str, seed: int, split: Split, config: SamplesConfig) -> str:
    """What a world's samples depend on: generator version, world, seed, split, settings
    (the seed lists aside, so that adding seeds keeps the files made so far)."""
    settings = config.model_dump(mode="json", exclude={"seeds", "threads"})
    text = json.dumps([GENERATOR_VERSION, world_name, seed, split, settings], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def existing_key(path: Path) -> str | None:
    """The ``key`` of a complete samples file at ``path``, else None."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return str(f["key"])
    except (OSError, ValueError, KeyError):
        return None


def simulate_samples(
    world_name: str,
    seed: int,
    config: SamplesConfig,
    out_path: str | Path,
    split: Split = "train",
    progress: Progress | None = None,
) -> Path:
    """Samples of world ``world_name`` of ``seed`` for ``split`` -> ``out_path`` (``.npz``).

    Raises ``ConfigError`` when ``seed`` is not one of the config's ``split`` seeds of that
    world (so that no validation or test world reaches training data).
    """
    progress = progress or NoProgress()
    out_path = Path(out_path)
    actual = config.split_of(world_name, seed)
    if actual != split:
        where = f"a {actual} seed" if actual else "in no split of the config"
        raise ConfigError(
            f"{world_name} seed {seed} is {where}: refusing to write {split} samples for it"
        )
    key = samples_key(world_name, seed, split, config)
    if existing_key(out_path) == key:
        log.info("%s: complete, kept", out_path)
        return out_path
    t0 = time.perf_counter()
    plan = config.worlds[world_name]
    world = build_world(world_name, seed, plan.route_length_m, draw_style(config.variety, seed))
    map_points, _ = lidar_map(world, config.lidar, seed, progress)
    projector = CompiledMapProjector(map_points)

    conditions = config.conditions(world_name, seed, split)
    traversals, looks = [], []
    for k, name in enumerate(conditions):
        looks.append(draw_look(config.variety, seed, k, config.camera.eye_height_m))
        traversals.append(sample_traversal(world, name, k, looks[-1], config, seed))
    n = sum(len(spaced(t, config)) for t in traversals)
    advance = progress.task(f"samples {out_path.stem}", n)
    parts = [
        sequence_samples(t, projector, config.data, config.input_size, advance) for t in traversals
    ]

    names = [f"{split}_{k:02d}_{c}" for k, c in enumerate(conditions)]
    condition_names = sorted(set(conditions))
    seq_index = np.concatenate([np.full(len(p[0]), k, np.int64) for k, p in enumerate(parts)])
    frame_index = np.concatenate([p[0] for p in parts]).astype(np.int64)
    samples = TrainingSamples(
        images=np.concatenate([p[1] for p in parts]),
        ranges=np.concatenate([p[2] for p in parts]),
        positions_xyz=np.stack(
            [traversals[k].poses_gt.T_world_cam[f, :3, 3] for k, f in zip(seq_index, frame_index)]
        ),
        sequence_index=seq_index,
        frame_index=frame_index,
        condition=np.asarray([condition_names.index(conditions[k]) for k in seq_index]),
        sequence_names=names,
        condition_names=condition_names,
        rotations_deg=np.asarray(config.data.rotations_deg),
    )
    meta = {
        "generator_version": GENERATOR_VERSION,
        "world": world_name,
        "seed": seed,
        "split": split,
        "conditions": conditions,
        "route_length_m": round(world.route_length_m(), 2),
        "map_points": len(map_points),
        "camera_height_m": [round(x.eye_height_m, 3) for x in looks],
        "camera_pitch_deg": [round(x.pitch_deg, 2) for x in looks],
        "camera_roll_deg": [round(x.roll_deg, 2) for x in looks],
        "exposure_factor": [round(x.exposure_factor, 3) for x in looks],
        "render_size": [config.camera.width, config.camera.height],
        "variety": config.variety.enabled,
    }
    samples.save(out_path, key, meta)
    log.info("%s: %d samples in %.1f s", out_path, len(samples), time.perf_counter() - t0)
    return out_path


def spaced(traversal: RenderedTraversal, config: SamplesConfig) -> np.ndarray:
    """Frame indices ``[K]`` of a traversal's samples (as ``sequence_samples`` picks them)."""
    return spaced_frame_indices(traversal.poses_gt.positions_xyz, config.data.sample_spacing_m)
