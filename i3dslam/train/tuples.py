"""Training samples and tuples from the train traversals of a dataset, cached as one ``.npz``.

A *sample* is a frame of a train traversal, taken about every ``sample_spacing_m`` of
walking. For each sample and each yaw rotation ``r`` in {0, step, ..., 360 - step} the cache
holds

* the image input ``[3 x H x W]`` (uint8): the full-resolution frame rotated by a circular
  column shift (``roll_equirect``) *before* it is squeezed to the network input, so that
  the rotation costs no resolution (30 deg = 85.3 columns of a 1024-wide frame, rounded to
  whole columns; 5.3 columns of a 64-wide input would not be);
* the map range projection ``[1 x H x W]`` (float16, normalized by ``max_range_m``) at the
  sample's ground-truth pose turned by the same yaw, made by a *roll*: the map is projected
  once at ``f`` times the width (``f`` makes every rotation a whole number of fine columns),
  rolled like the image, and each run of ``f`` fine columns is reduced to its nearest
  return. That equals a projection from the pose turned about the camera's own vertical
  axis (the rotation ``roll_equirect`` applies to the image), costs one projection instead
  of one per rotation, and matches ``yaw_rotated`` for a level camera.

plus its position, traversal, frame, condition label (index into the sorted condition
names of the train traversals) and world (``world_index``: 0 for a dataset's own samples;
samples of several procedural worlds are concatenated by ``train/worlds.py``, each world's
positions in its own frame). Decoding the full-resolution frames is the expensive part;
it is done once per dataset and settings, with a progress bar.

A *tuple* ``S = [S_a, {S_rot}, {S_pos}, {S_neg}]`` (``TupleSampler``) picks, for an anchor
sample at a random rotation, ``n_rot`` other rotations of it, ``n_pos`` positives (samples
of *other* traversals of the same world, i.e. other conditions, within ``d_pos_m``) and
``n_neg`` negatives (samples of the same world farther than ``d_neg_m``, or of any other
world), each at a random rotation (positions of different worlds are never compared); the
same indices give the tuple in both domains (images and range projections). The sampler
lives in ``train/sampler.py``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..dataset import Dataset
from ..errors import DataError
from ..loc.inputs import image_input, range_input
from ..loc.map_keyframes import spaced_frame_indices
from ..progress import NoProgress, Progress
from ..projection import MapProjector, roll_equirect
from .config import DataConfig

logger = logging.getLogger(__name__)

CACHE_VERSION = 1


@dataclass
class TrainingSamples:
    """Cached inputs of ``S`` samples at ``R`` rotations (see the module docstring).

    images ``[S, R, 3, H, W]`` uint8; ranges ``[S, R, 1, H, W]`` float16 in [0, 1];
    positions_xyz ``[S, 3]`` (each in its world's frame); sequence_index, frame_index,
    condition, world_index ``[S]`` int64; sequence_names, condition_names, world_names:
    lists; rotations_deg ``[R]``. ``world_index`` None: all of world 0. ``input_size`` and
    ``image_input_size``: the range and image batches' sizes when a model's inputs are
    smaller than the stored ``H = W`` (whole fractions of it; see ``at_input_size``), None:
    as stored.
    """

    images: np.ndarray
    ranges: np.ndarray
    positions_xyz: np.ndarray
    sequence_index: np.ndarray
    frame_index: np.ndarray
    condition: np.ndarray
    sequence_names: list[str]
    condition_names: list[str]
    rotations_deg: np.ndarray
    world_index: np.ndarray | None = None
    world_names: list[str] | None = None
    input_size: int | None = None
    image_input_size: int | None = None

    def __post_init__(self) -> None:
        if self.world_index is None:
            self.world_index = np.zeros(len(self.positions_xyz), np.int64)
        if self.world_names is None:
            n_worlds = int(self.world_index.max(initial=0)) + 1
            self.world_names = [f"world{k}" for k in range(n_worlds)]

    def __len__(self) -> int:
        return len(self.positions_xyz)

    @property
    def n_rotations(self) -> int:
        return self.images.shape[1]

    @property
    def pool_factor(self) -> int:
        """Stored range pixels per batch pixel (per side)."""
        return 1 if self.input_size is None else self.ranges.shape[-1] // self.input_size

    @property
    def image_pool_factor(self) -> int:
        """Stored image pixels per batch pixel (per side)."""
        size = self.image_input_size
        return 1 if size is None else self.images.shape[-1] // size

    def at_input_size(self, size: int, image_size: int | None = None) -> TrainingSamples:
        """These samples (arrays shared) with range batches of ``size x size`` and image
        batches of ``image_size x image_size`` (None: ``size``): images area-averaged and
        ranges nearest-return pooled from the stored ``H``, as ``image_input`` and a
        projection at that size would make them from the full-resolution frame and the map."""
        H = self.images.shape[-1]
        image_size = size if image_size is None else image_size
        for want in (size, image_size):
            if want > H or H % want:
                raise DataError(
                    f"samples of {H}x{H} cannot feed a {want}x{want} model input "
                    "(needs a whole fraction)"
                )
        sizes = (None if size == H else size, None if image_size == H else image_size)
        if sizes == (self.input_size, self.image_input_size):
            return self
        return replace(self, input_size=sizes[0], image_input_size=sizes[1])

    def image_batch(self, sample: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Images ``[*shape, 3, h, h]`` float32 in [0, 1] of index arrays of one shape
        (``h`` = ``image_input_size`` or the stored size)."""
        x = self.images[sample, rotation]
        f = self.image_pool_factor
        if f == 1:
            return x.astype(np.float32) / 255.0
        h = x.shape[-1] // f
        x = x.reshape(*x.shape[:-2], h, f, h, f).astype(np.float32).mean(axis=(-3, -1))
        return x / 255.0

    def range_batch(self, sample: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Normalized ranges ``[*shape, 1, h, h]`` float32 of index arrays of one shape."""
        y = self.ranges[sample, rotation].astype(np.float32)
        f = self.pool_factor
        if f == 1:
            return y
        h = y.shape[-1] // f
        y = np.where(y > 0, y, np.inf).reshape(*y.shape[:-2], h, f, h, f).min(axis=(-3, -1))
        return np.where(np.isfinite(y), y, 0.0).astype(np.float32)

    # ------------------------------------------------------------------ files

    def save(self, path: Path, key: str, meta: dict | None = None) -> Path:
        """Write the arrays (and ``meta`` as a json string, e.g. a world file's world type,
        seed and split) to ``path`` atomically."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        names = json.dumps({"sequences": self.sequence_names, "conditions": self.condition_names})
        extra = {} if meta is None else {"meta": np.array(json.dumps(meta))}
        np.savez(
            tmp,
            **extra,
            key=np.array(key),
            names=np.array(names),
            images=self.images,
            ranges=self.ranges,
            positions_xyz=self.positions_xyz,
            sequence_index=self.sequence_index,
            frame_index=self.frame_index,
            condition=self.condition,
            rotations_deg=self.rotations_deg,
            world_index=self.world_index,
            world_names=np.array(json.dumps(self.world_names)),
        )
        tmp.replace(path)
        return path

    @staticmethod
    def load(path: Path, key: str) -> TrainingSamples | None:
        """The cache at ``path`` if it exists and was made with ``key``; else None."""
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as f:
                if str(f["key"]) != key:
                    logger.info("%s: made with other settings, rebuilding", path)
                    return None
                return samples_from_arrays(f)
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
            logger.warning("%s: unreadable sample cache (%s), rebuilding", path, exc)
            return None


def samples_from_arrays(f) -> TrainingSamples:
    """``TrainingSamples`` of an opened ``.npz`` of ``TrainingSamples.save``'s arrays (caches
    written before ``world_index`` existed: all world 0)."""
    names = json.loads(str(f["names"]))
    world = f["world_index"] if "world_index" in f else None
    world_names = json.loads(str(f["world_names"])) if "world_names" in f else None
    return TrainingSamples(
        f["images"],
        f["ranges"],
        f["positions_xyz"],
        f["sequence_index"],
        f["frame_index"],
        f["condition"],
        names["sequences"],
        names["conditions"],
        f["rotations_deg"],
        world,
        world_names,
    )


def cache_key(dataset: Dataset, config: DataConfig, size: int) -> str:
    """What the cache depends on: the train traversals (names, conditions, poses), the map
    and the data settings; not the folder's path, so a moved or linked dataset reuses it."""
    h = hashlib.sha256()
    for s in dataset.split("train"):
        h.update(f"{s.name}|{s.meta.condition}|{len(s)}|".encode())
        h.update(np.ascontiguousarray(s.poses_gt.T_world_cam).tobytes())
    h.update(f"{len(dataset.map_points())}|{CACHE_VERSION}|{size}|".encode())
    h.update(config.model_dump_json().encode())
    return h.hexdigest()[:16]


def fine_factor(width: int, n_rotations: int) -> int:
    """Smallest ``f`` such that a turn of ``360 / n_rotations`` deg is whole columns of an
    ``f * width`` wide equirect image."""
    return n_rotations // math.gcd(width, n_rotations)


def nearest_return_pool(range_m: np.ndarray, factor: int) -> np.ndarray:
    """``[H, factor * W]`` ranges (0 = empty) -> ``[H, W]``: nearest return per run of
    ``factor`` columns, i.e. the projection at width ``W`` (``pixel_index`` bins nest)."""
    H, W_fine = range_m.shape
    r = np.where(range_m > 0, range_m, np.inf).reshape(H, W_fine // factor, factor).min(axis=2)
    return np.where(np.isfinite(r), r, 0.0).astype(np.float32)


def sequence_key(seq, dataset: Dataset, config: DataConfig, size: int) -> str:
    """What one traversal's part of the cache depends on."""
    h = hashlib.sha256(f"{seq.name}|{len(seq)}|{len(dataset.map_points())}|".encode())
    h.update(np.ascontiguousarray(seq.poses_gt.T_world_cam).tobytes())
    h.update(f"{CACHE_VERSION}|{size}|{config.model_dump_json()}".encode())
    return h.hexdigest()[:16]


def sequence_samples(
    seq, projector: MapProjector, config: DataConfig, size: int, advance
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames ``[n]``, images ``[n, R, 3, H, W]`` uint8 and ranges ``[n, R, 1, H, W]``
    float16 of one traversal's samples."""
    rotations = np.radians(config.rotations_deg)
    frames = spaced_frame_indices(seq.poses_gt.positions_xyz, config.sample_spacing_m)
    images = np.zeros((len(frames), len(rotations), 3, size, size), np.uint8)
    ranges = np.zeros((len(frames), len(rotations), 1, size, size), np.float16)
    fine = fine_factor(size, len(rotations))
    for i, frame in enumerate(frames):
        rgb = seq.load_image(int(frame))  # decoding the full-resolution frame: the slow part
        fine_m = projector.project(
            seq.poses_gt.T_world_cam[frame], config.max_range_m, size, fine * size
        )
        for r, yaw_rad in enumerate(rotations):
            images[i, r] = np.round(image_input(roll_equirect(rgb, yaw_rad), size) * 255.0)
            range_m = nearest_return_pool(roll_equirect(fine_m, yaw_rad), fine)
            ranges[i, r] = range_input(range_m, config.max_range_m)
        advance(1)
    return frames, images, ranges


def build_training_samples(
    dataset: Dataset,
    config: DataConfig,
    size: int = 64,
    progress: Progress | None = None,
    parts_dir: Path | None = None,
) -> TrainingSamples:
    """Decode, rotate and project every sample of the train traversals (the slow part).

    With ``parts_dir``, each traversal's samples are also kept there as they are made and
    reused from there, so that an interrupted build (or one on a dataset whose traversals
    are still being written) does not start over.
    """
    seqs = dataset.split("train")
    if not seqs:
        raise DataError(f"{dataset.root}: no train traversals in splits.yaml")
    conditions = sorted({s.meta.condition for s in seqs})
    from ..sim.compiled_projection import CompiledMapProjector  # (sim imports this module)

    projector = CompiledMapProjector(dataset.map_points())  # ~2.7x faster, the same ranges
    n = sum(
        len(spaced_frame_indices(s.poses_gt.positions_xyz, config.sample_spacing_m)) for s in seqs
    )
    advance = (progress or NoProgress()).task("training samples", n)
    parts = []
    for seq in seqs:
        part = None
        if parts_dir is not None:
            part = parts_dir / f"{seq.name}_{sequence_key(seq, dataset, config, size)}.npz"
        if part is not None and part.is_file():
            with np.load(part) as f:
                parts.append((f["frames"], f["images"], f["ranges"]))
            advance(len(parts[-1][0]))
            continue
        parts.append(sequence_samples(seq, projector, config, size, advance))
        if part is not None:
            part.parent.mkdir(parents=True, exist_ok=True)
            tmp = part.with_name(part.name + ".tmp.npz")
            np.savez(tmp, frames=parts[-1][0], images=parts[-1][1], ranges=parts[-1][2])
            tmp.replace(part)
    seq_index = np.concatenate([np.full(len(p[0]), k, np.int64) for k, p in enumerate(parts)])
    frame_index = np.concatenate([p[0] for p in parts]).astype(np.int64)
    positions = np.stack(
        [seqs[k].poses_gt.T_world_cam[f, :3, 3] for k, f in zip(seq_index, frame_index)]
    )
    condition = np.asarray([conditions.index(seqs[k].meta.condition) for k in seq_index], np.int64)
    return TrainingSamples(
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2] for p in parts]),
        positions,
        seq_index,
        frame_index,
        condition,
        [s.name for s in seqs],
        conditions,
        np.asarray(config.rotations_deg),
    )


def load_training_samples(
    dataset: Dataset,
    config: DataConfig,
    cache_path: Path,
    size: int = 64,
    progress: Progress | None = None,
) -> TrainingSamples:
    """The samples from ``cache_path`` if it fits ``dataset`` and ``config``, else build and
    cache them there."""
    key = cache_key(dataset, config, size)
    samples = TrainingSamples.load(cache_path, key)
    if samples is not None:
        logger.info("training samples from cache %s", cache_path)
        return samples
    parts_dir = cache_path.with_name(cache_path.stem + "_parts")
    samples = build_training_samples(dataset, config, size, progress, parts_dir)
    samples.save(cache_path, key)
    shutil.rmtree(parts_dir, ignore_errors=True)
    logger.info("cached %d training samples at %s", len(samples), cache_path)
    return samples
