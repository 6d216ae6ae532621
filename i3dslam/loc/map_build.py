"""Build the map database: descriptors of map range projections at the map keyframes.

``build_map_database`` renders a range projection of the offline LiDAR map at every map
keyframe (``map_keyframe_poses``, about every ``spacing_m`` along the mapping traversal, at
the query camera's height; or ``grid_keyframe_poses``, on the map's walkable ground, for a
map without its trajectory), describes them with ``DescriptorModel.describe_ranges`` in
batches and returns a ``MapDatabase``. ``describe_sequence_images`` describes the camera
frames of a traversal (the queries) the same way.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Literal

import numpy as np
import torch

from ..dataset import Dataset, Sequence
from ..errors import ConfigError, DataError
from ..models.base import DescriptorModel
from ..models.errors import ModelError
from ..progress import NoProgress, Progress
from ..projection import MapProjector
from .database import MapDatabase
from .inputs import image_input, range_input, to_batch
from .map_keyframes import (
    GridKeyframeConfig,
    camera_height_offset_m,
    grid_keyframe_poses,
    map_keyframe_poses,
)

KeyframeSource = Literal["auto", "trajectory", "grid"]

logger = logging.getLogger(__name__)


def _describe_in_batches(
    make_input: Callable[[int], np.ndarray],
    n: int,
    describe: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor | None]],
    device: torch.device,
    batch_size: int,
    advance: Callable[[int], None],
) -> tuple[np.ndarray, np.ndarray | None]:
    """``describe`` (descriptors, ranges or None) over inputs ``0..n-1`` in batches ->
    ``(desc [n, D] float32, ranges [n, H, W] float32 or None)``."""
    desc, ranges = [], []
    for start in range(0, n, batch_size):
        items = range(start, min(n, start + batch_size))
        d, r = describe(to_batch([make_input(i) for i in items], device))
        desc.append(d.float().cpu().numpy())
        if r is not None:
            ranges.append(r[:, 0].float().cpu().numpy())
        advance(len(items))
    return np.concatenate(desc), (np.concatenate(ranges) if ranges else None)


def describe_ranges_at(
    projector: MapProjector,
    T_world_cam: np.ndarray,
    model: DescriptorModel,
    max_range_m: float | None = None,
    batch_size: int = 64,
    advance: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors ``[K, D]`` of the map projections at poses ``T_world_cam`` ``[K, 4, 4]``,
    and the projections ``[K, H, W]`` themselves (normalized by ``max_range_m``; None: the
    model's ``range_scale_m``, as in its training)."""
    max_range_m = model.range_scale_m if max_range_m is None else max_range_m

    def make_input(i: int) -> np.ndarray:
        range_m = projector.project(T_world_cam[i], max_range_m, model.height, model.width)
        return range_input(range_m, max_range_m)

    def describe(y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return model.describe_ranges(y), y

    advance = advance or (lambda n=1: None)
    with torch.no_grad():
        return _describe_in_batches(
            make_input, len(T_world_cam), describe, model.device, batch_size, advance
        )


def check_build_options(
    spacing_m: float, height_offset_m: float | None, keyframes: str = "auto"
) -> None:
    """``ConfigError`` unless the keyframe spacing is positive, the height offset (when
    given) a finite number and ``keyframes`` a keyframe source; raised before any work."""
    if keyframes not in ("auto", "trajectory", "grid"):
        raise ConfigError(f"--keyframes must be auto, trajectory or grid, got '{keyframes}'")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ConfigError(f"--spacing must be a positive number of metres, got {spacing_m}")
    if height_offset_m is not None and not math.isfinite(height_offset_m):
        raise ConfigError(
            f"--height-offset must be a finite number of metres, got {height_offset_m}"
        )


def resolve_keyframe_source(dataset: Dataset, keyframes: KeyframeSource) -> str:
    """``trajectory`` or ``grid`` for ``keyframes`` (``auto``: the mapping trajectory when
    ``map/lidar_poses.tum`` exists); ``DataError`` for ``trajectory`` without one."""
    check_build_options(1.0, None, keyframes)
    if keyframes == "auto":
        return "grid" if dataset.lidar_poses is None else "trajectory"
    if keyframes == "trajectory" and dataset.lidar_poses is None:
        raise DataError(
            f"{dataset.root / 'map' / 'lidar_poses.tum'}: file not found (--keyframes grid "
            "places keyframes on the map's ground instead)"
        )
    return keyframes


def trajectory_height_offset_m(dataset: Dataset, height_offset_m: float | None) -> float:
    """Height (m) of trajectory keyframes above the mapping LiDAR: ``height_offset_m``, else
    ``map/rig.yaml``'s, else the train cameras' median height above the LiDAR poses."""
    source = "the height offset"
    if height_offset_m is None:
        height_offset_m = dataset.rig.camera_height_above_lidar_m
        source = f"{dataset.root / 'map' / 'rig.yaml'}: camera_height_above_lidar_m"
    if height_offset_m is None:
        train = [s.poses_gt for s in dataset.split("train") if s.poses_gt is not None]
        height_offset_m = camera_height_offset_m(dataset.lidar_poses, train)
        source = f"{dataset.root}: the train cameras' height above the LiDAR"
    if not math.isfinite(height_offset_m):
        raise DataError(f"{source} is {height_offset_m}, not a finite number of metres")
    return height_offset_m


def build_map_database(
    dataset: Dataset,
    model: DescriptorModel,
    spacing_m: float = 1.0,
    max_range_m: float | None = None,
    batch_size: int = 64,
    progress: Progress | None = None,
    meta: dict | None = None,
    height_offset_m: float | None = None,
    keyframes: KeyframeSource = "auto",
    grid: GridKeyframeConfig | None = None,
) -> MapDatabase:
    """Describe the map of ``dataset`` at keyframes every ``spacing_m`` of the mapping traversal.

    Args:
        dataset: an opened dataset (its map is read here if it was not yet).
        model: the descriptor model (eval mode is set here); ranges are normalized by
            ``max_range_m`` (None: the model's ``range_scale_m``, as in training).
        meta: more entries for the database's meta (e.g. ``{"ckpt": path}``).
        height_offset_m: keyframes this far above the mapping LiDAR (world z); None: the
            dataset's ``map/rig.yaml`` says, else the train traversals' cameras' median
            height above it (``camera_height_offset_m``), else 0 (trajectory keyframes).
        keyframes: ``trajectory`` (along ``map/lidar_poses.tum``), ``grid`` (on the map's
            walkable ground, ``grid`` config; its spacing is ``spacing_m``) or ``auto`` (the
            trajectory when the dataset has one, else the grid).
    Returns:
        the ``MapDatabase`` (``desc_db [K, D]``, ``T_world_key [K, 4, 4]``, the projections
        ``range_db [K, H, W]`` for re-ranking).
    """
    model.eval()
    check_build_options(spacing_m, height_offset_m)
    max_range_m = model.range_scale_m if max_range_m is None else max_range_m
    source = resolve_keyframe_source(dataset, keyframes)
    if source == "grid":
        grid = (grid or GridKeyframeConfig()).model_copy(update={"spacing_m": spacing_m})
        logger.info("map keyframes: a grid on the map's walkable ground (%s)", dataset.map_path)
        try:
            T_world_key = grid_keyframe_poses(dataset.map_points(), grid)
        except DataError as exc:
            raise DataError(f"{dataset.map_path}: {exc}") from None
        keyframe_info = {"keyframes": "grid", "camera_height_m": grid.camera_height_m}
    else:
        logger.info("map keyframes: along %s", dataset.root / "map" / "lidar_poses.tum")
        height_offset_m = trajectory_height_offset_m(dataset, height_offset_m)
        T_world_key = map_keyframe_poses(dataset.lidar_poses, spacing_m, height_offset_m)
        keyframe_info = {"keyframes": "trajectory", "height_offset_m": height_offset_m}
    projector = MapProjector(dataset.map_points())
    advance = (progress or NoProgress()).task("describe map keyframes", len(T_world_key))
    desc_db, range_db = describe_ranges_at(
        projector, T_world_key, model, max_range_m, batch_size, advance
    )
    if range_db is not None and not np.any(range_db > 0):
        raise DataError(
            f"{dataset.root}: every map projection is empty (keyframes outside the "
            "map? check the height offset and map/map.pcd)"
        )
    info = {
        "model": type(model).__name__,
        "dataset": str(dataset.root),
        "spacing_m": spacing_m,
        **keyframe_info,
        "max_range_m": max_range_m,
        "descriptor_dim": int(desc_db.shape[1]),
        **(meta or {}),
    }
    logger.info("map database: %d keyframes, D = %d", len(desc_db), desc_db.shape[1])
    return MapDatabase(desc_db, T_world_key, info, range_db)


def describe_sequence_images(
    sequence: Sequence,
    model: DescriptorModel,
    frame_indices: Iterable[int],
    batch_size: int = 32,
    progress: Progress | None = None,
) -> np.ndarray:
    """Descriptors ``[Q, D]`` (float32, L2-normalized) of the frames ``frame_indices`` of
    ``sequence``, each decoded and squeezed to the model's input size (``image_input``)."""
    return describe_sequence_images_and_ranges(
        sequence, model, frame_indices, batch_size, progress
    )[0]


def describe_sequence_images_and_ranges(
    sequence: Sequence,
    model: DescriptorModel,
    frame_indices: Iterable[int],
    batch_size: int = 32,
    progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """As ``describe_sequence_images``, plus the model's range predictions ``[Q, H, W]``
    (``DescriptorModel.describe_images_and_ranges``; None for models without a transfer)."""
    model.eval()
    frames = [int(i) for i in frame_indices]
    advance = (progress or NoProgress()).task(f"describe {sequence.name}", len(frames))
    if not frames:
        empty = np.zeros((0, model.height, model.width), np.float32) if model.has_transfer else None
        return np.zeros((0, model.descriptor_dim), dtype=np.float32), empty

    def make_input(i: int) -> np.ndarray:
        return image_input(sequence.load_image(frames[i]), model.image_height)

    if model.height != model.width:  # image_input squeezes to a square
        raise ModelError(f"image inputs are square, model wants {model.height}x{model.width}")
    with torch.no_grad():
        return _describe_in_batches(
            make_input,
            len(frames),
            model.describe_images_and_ranges,
            model.device,
            batch_size,
            advance,
        )
