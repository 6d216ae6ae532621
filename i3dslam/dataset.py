"""The one on-disk dataset format that the simulator writes and every importer targets.

::

    DATASET/
      splits.yaml                     train: [names], eval: [names]
      map/map.pcd                     offline LiDAR map, world frame, voxel-downsampled
      map/lidar_poses.tum             poses T_world_lidar of the mapping traversal
      map/rig.yaml                    optional: camera_height_above_lidar_m (query camera's
                                      carrying height minus the mapping LiDAR's, metres)
      sequences/<name>/images/000000.png   equirect RGB frames, 6-digit index from 0; a frame
                                      may be 000000.jpg instead (kept as recorded)
      sequences/<name>/timestamps.txt frame times, seconds, one per line, in frame order
      sequences/<name>/poses_gt.tum   optional: T_world_cam, one line per frame, same times
      sequences/<name>/meta.yaml      world, condition, camera model/resolution, seed
      sequences/<name>/scans/         optional: LiDAR scans (see ``i3dslam.io.scans``)

Datasets written before ``timestamps.txt`` existed keep their frame times in
``poses_gt.tum`` only; they still open. A recording usually has no ground truth:
``Sequence.poses_gt`` is then ``None`` and ``Sequence.require_gt`` raises ``DataError``
naming the missing file for the code that needs it (evaluation, training).

``Dataset.open`` validates all of it (missing images, bad pose lines with their line
number, times that disagree, an empty map, splits naming unknown sequences or a sequence in
both splits) and raises ``DataError`` naming the file and the problem. Images are decoded
lazily, one at a time.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import yaml
from pydantic import Field, ValidationError

from .config import StrictModel
from .errors import DataError
from .geometry import Trajectory, read_numeric_rows, read_tum, write_tum

IMAGE_NAME_DIGITS = 6
IMAGE_SUFFIXES = (".png", ".jpg")
# timestamps.txt keeps 9 decimals, poses_gt.tum 6: times agree when within this
_TIME_TOLERANCE_SEC = 2e-6


class CameraMeta(StrictModel):
    model: Literal["EQUIRECTANGULAR"] = "EQUIRECTANGULAR"
    width: int = Field(ge=2)
    height: int = Field(ge=1)
    rate_hz: float = Field(gt=0)


class SequenceMeta(StrictModel):
    """``meta.yaml`` of one traversal."""

    world: str
    condition: str
    camera: CameraMeta
    seed: int | None = None
    source: str = "sim"
    notes: dict[str, Any] = {}


class RigMeta(StrictModel):
    """``map/rig.yaml``: how the query camera is carried relative to the mapping LiDAR."""

    camera_height_above_lidar_m: float | None = None


class Splits(StrictModel):
    train: list[str]
    eval: list[str]


def image_name(index: int, suffix: str = ".png") -> str:
    return f"{index:0{IMAGE_NAME_DIGITS}d}{suffix}"


def read_timestamps(path: Path) -> np.ndarray:
    """``timestamps.txt`` -> ``[N]`` float64 seconds, strictly increasing (checked per line)."""
    rows, line_numbers = read_numeric_rows(path, 1, "timestamps", what="timestamps")
    t_sec = rows[:, 0]
    bad = np.flatnonzero(np.diff(t_sec) <= 0.0)
    if len(bad):
        raise DataError(
            f"{path}:{line_numbers[bad[0] + 1]}: timestamp {t_sec[bad[0] + 1]} "
            f"does not increase (previous {t_sec[bad[0]]})"
        )
    return t_sec


def write_timestamps(path: Path, t_sec: np.ndarray) -> Path:
    _write_atomic(path, "".join(f"{t:.9f}\n" for t in np.asarray(t_sec, float)).encode())
    return path


def read_yaml(path: Path, model: type[StrictModel]) -> Any:
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        data = yaml.safe_load(path.read_text())
        return model.model_validate(data if data is not None else {})
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not valid YAML ({exc})") from None
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "<root>"
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        raise DataError(f"{path}: {key}: {msg}") from None


def _write_atomic(path: Path, data: bytes) -> None:
    """Write through a temporary file so that a crash never leaves half a file behind."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- reading


@dataclass
class Sequence:
    """One traversal: ``len(seq)`` frames at times ``t_sec`` ``[N]``, metadata, and the
    ground-truth poses ``T_world_cam`` when the recording has them (else ``None``)."""

    name: str
    root: Path
    meta: SequenceMeta
    t_sec: np.ndarray
    poses_gt: Trajectory | None
    image_files: list[str] = field(default_factory=list, repr=False)

    def __len__(self) -> int:
        return len(self.t_sec)

    def require_gt(self, purpose: str = "this command") -> Trajectory:
        """The ground truth, or a ``DataError`` naming the missing file."""
        if self.poses_gt is None:
            raise DataError(
                f"{self.root / 'poses_gt.tum'}: {purpose} needs ground truth, "
                "but this sequence has none"
            )
        return self.poses_gt

    def image_path(self, index: int) -> Path:
        name = self.image_files[index] if self.image_files else image_name(index)
        return self.root / "images" / name

    def load_image(self, index: int) -> np.ndarray:
        """Frame ``index`` as ``[H, W, 3]`` uint8 RGB; unreadable or mis-sized -> DataError."""
        if not 0 <= index < len(self):
            raise DataError(f"{self.root}: frame {index} out of range (0..{len(self) - 1})")
        path = self.image_path(index)
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DataError(f"{path}: missing or unreadable image")
        want = (self.meta.camera.height, self.meta.camera.width)
        if bgr.shape[:2] != want:
            raise DataError(
                f"{path}: image is {bgr.shape[1]}x{bgr.shape[0]}, meta.yaml says "
                f"{want[1]}x{want[0]}"
            )
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def verify_images(self, advance: Callable[[int], None] | None = None) -> None:
        """Decode every frame (a corrupt PNG/JPEG is found before a long run) -> DataError
        naming the first bad file. ``advance(1)`` is called per frame."""
        for i in range(len(self)):
            self.load_image(i)
            if advance is not None:
                advance(1)

    @staticmethod
    def open(root: Path) -> Sequence:
        root = Path(root)
        meta = read_yaml(root / "meta.yaml", SequenceMeta)
        times_path, gt_path = root / "timestamps.txt", root / "poses_gt.tum"
        poses = read_tum(gt_path) if gt_path.is_file() else None
        if times_path.is_file():
            t_sec = read_timestamps(times_path)
            if poses is not None:
                _check_same_times(gt_path, poses.t_sec, times_path, t_sec)
        elif poses is not None:
            t_sec = poses.t_sec
        else:
            raise DataError(f"{times_path}: frame timestamps not found (nor poses_gt.tum)")
        image_files = _list_images(
            root / "images", len(t_sec), times_path.name if times_path.is_file() else gt_path.name
        )
        return Sequence(root.name, root, meta, t_sec, poses, image_files)


def _check_same_times(gt_path: Path, t_gt: np.ndarray, times_path: Path, t_sec: np.ndarray):
    if len(t_gt) != len(t_sec):
        raise DataError(
            f"{gt_path}: {len(t_gt)} poses but {len(t_sec)} frames in {times_path.name}"
        )
    bad = np.flatnonzero(np.abs(t_gt - t_sec) > _TIME_TOLERANCE_SEC)
    if len(bad):
        raise DataError(
            f"{gt_path}: pose {bad[0]} at t={t_gt[bad[0]]:.6f} s, but frame "
            f"{bad[0]} of {times_path.name} at t={t_sec[bad[0]]:.6f} s"
        )


def _list_images(image_dir: Path, n_frames: int, times_name: str) -> list[str]:
    """File names of frames ``0..n_frames-1`` (``.png`` or ``.jpg``); gaps, doubles and extra
    images -> DataError."""
    if not image_dir.is_dir():
        raise DataError(f"{image_dir}: image folder not found")
    present = {p.name for p in image_dir.iterdir() if p.suffix in IMAGE_SUFFIXES}
    names = []
    for i in range(n_frames):
        found = [image_name(i, sfx) for sfx in IMAGE_SUFFIXES if image_name(i, sfx) in present]
        if not found:
            raise DataError(
                f"{image_dir / image_name(i)}: missing image ({times_name} has {n_frames} frames)"
            )
        if len(found) > 1:
            raise DataError(f"{image_dir / found[0]}: frame {i} is there as {' and '.join(found)}")
        names.append(found[0])
    extra = len(present) - n_frames
    if extra > 0:
        raise DataError(f"{image_dir}: {extra} more images than frames in {times_name}")
    return names


@dataclass
class Dataset:
    """A validated dataset folder (see the module docstring for the layout)."""

    root: Path
    splits: Splits
    sequences: dict[str, Sequence]
    lidar_poses: Trajectory | None  # None: a map without its mapping trajectory (a survey)
    rig: RigMeta = field(default_factory=RigMeta)
    _map_points: np.ndarray | None = field(default=None, repr=False)

    @property
    def map_path(self) -> Path:
        return self.root / "map" / "map.pcd"

    def map_points(self) -> np.ndarray:
        """The offline map, ``[M, 3]`` float32 world-frame points (read once, cached)."""
        if self._map_points is None:
            from .map_io import read_map_pcd

            self._map_points = read_map_pcd(self.map_path)
        return self._map_points

    def split(self, name: Literal["train", "eval"]) -> list[Sequence]:
        return [self.sequences[n] for n in getattr(self.splits, name)]

    @staticmethod
    def open(root: str | Path, load_map: bool = True) -> Dataset:
        """Open and validate ``root``; ``load_map=False`` skips reading the point cloud."""
        root = Path(root)
        if not root.is_dir():
            raise DataError(f"{root}: dataset folder not found")
        # a map alone (`map import`, `map from-scans`): no traversals yet
        map_only = not (root / "splits.yaml").is_file() and not any(root.glob("sequences/*"))
        splits = Splits(train=[], eval=[]) if map_only else read_yaml(root / "splits.yaml", Splits)
        both = sorted(set(splits.train) & set(splits.eval))
        if both:
            raise DataError(
                f"{root / 'splits.yaml'}: sequence '{both[0]}' is in both train "
                "and eval (evaluation would score frames it trained on)"
            )
        seq_root = root / "sequences"
        sequences = {}
        for name in [*splits.train, *splits.eval]:
            if not (seq_root / name).is_dir():
                raise DataError(f"{root / 'splits.yaml'}: sequence '{name}' not in {seq_root}")
            sequences[name] = Sequence.open(seq_root / name)
        if not (root / "map" / "map.pcd").is_file():
            raise DataError(f"{root / 'map' / 'map.pcd'}: map file not found")
        rig_path = root / "map" / "rig.yaml"
        rig = read_yaml(rig_path, RigMeta) if rig_path.is_file() else RigMeta()
        poses_path = root / "map" / "lidar_poses.tum"
        lidar_poses = read_tum(poses_path) if poses_path.is_file() else None
        dataset = Dataset(root, splits, sequences, lidar_poses, rig)
        if load_map:
            dataset.map_points()
        return dataset


# --------------------------------------------------------------------------- writing


class SequenceWriter:
    """Writes one traversal frame by frame; ``finish`` writes poses and metadata last."""

    def __init__(self, root: Path, meta: SequenceMeta, png_compression: int = 1) -> None:
        self.root = root
        self.meta = meta
        # Huffman-only with the SUB filter: rendered frames are noisy, so OpenCV's adaptive
        # filter choice and LZ matching gain nothing (encode 46 -> 28 ms, decode 15 -> 11 ms,
        # files 12 % smaller; still lossless)
        self.png_params = [
            cv2.IMWRITE_PNG_COMPRESSION,
            png_compression,
            cv2.IMWRITE_PNG_STRATEGY,
            cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
            cv2.IMWRITE_PNG_FILTER,
            cv2.IMWRITE_PNG_FILTER_SUB,
        ]
        (root / "images").mkdir(parents=True, exist_ok=True)

    def write_image(self, index: int, rgb: np.ndarray) -> Path:
        """Write frame ``index`` (``[H, W, 3]`` uint8 RGB)."""
        want = (self.meta.camera.height, self.meta.camera.width, 3)
        if rgb.shape != want or rgb.dtype != np.uint8:
            raise ValueError(f"frame {index}: expected uint8 {want}, got {rgb.dtype} {rgb.shape}")
        path = self.root / "images" / image_name(index)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), self.png_params)
        if not ok:
            raise DataError(f"{path}: PNG encoding failed")
        _write_atomic(path, buf.tobytes())
        return path

    def write_encoded(self, index: int, data: bytes, suffix: str) -> Path:
        """Write frame ``index`` as the PNG or JPEG bytes it was recorded in (no re-encoding)."""
        if suffix not in IMAGE_SUFFIXES:
            raise ValueError(f"frame {index}: image suffix must be one of {IMAGE_SUFFIXES}")
        path = self.root / "images" / image_name(index, suffix)
        _write_atomic(path, bytes(data))
        return path

    def finish(self, poses_gt: Trajectory | None = None, t_sec: np.ndarray | None = None) -> Path:
        """Write ``timestamps.txt`` (``t_sec``, else the poses' times), ``poses_gt.tum`` when
        there is ground truth, then ``meta.yaml``."""
        if t_sec is None:
            if poses_gt is None:
                raise ValueError("finish needs frame times: t_sec or poses_gt")
            t_sec = poses_gt.t_sec
        write_timestamps(self.root / "timestamps.txt", t_sec)
        if poses_gt is not None:
            write_tum(self.root / "poses_gt.tum", poses_gt)
        meta = yaml.safe_dump(self.meta.model_dump(mode="json"), sort_keys=False)
        _write_atomic(self.root / "meta.yaml", meta.encode())
        return self.root


class DatasetWriter:
    """Creates a dataset folder: the map, any number of sequences, then the splits."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        (self.root / "map").mkdir(parents=True, exist_ok=True)
        (self.root / "sequences").mkdir(parents=True, exist_ok=True)

    def write_map(
        self, points_world: np.ndarray, lidar_poses: Trajectory, rig: RigMeta | None = None
    ) -> Path:
        from .map_io import write_map_pcd

        if len(points_world) == 0:
            raise DataError(f"{self.root / 'map'}: refusing to write an empty map")
        write_tum(self.root / "map" / "lidar_poses.tum", lidar_poses)
        if rig is not None:
            text = yaml.safe_dump(rig.model_dump(mode="json"), sort_keys=False)
            _write_atomic(self.root / "map" / "rig.yaml", text.encode())
        return write_map_pcd(self.root / "map" / "map.pcd", points_world)

    def sequence(self, name: str, meta: SequenceMeta, png_compression: int = 1) -> SequenceWriter:
        return SequenceWriter(self.root / "sequences" / name, meta, png_compression)

    def write_splits(self, train: list[str], eval: list[str]) -> Path:
        text = yaml.safe_dump(Splits(train=train, eval=eval).model_dump(), sort_keys=False)
        _write_atomic(self.root / "splits.yaml", text.encode())
        return self.root / "splits.yaml"
