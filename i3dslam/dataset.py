"""The one on-disk dataset format that the simulator writes and every importer targets.

::

    DATASET/
      splits.yaml                     train: [names], eval: [names]
      map/map.pcd                     offline LiDAR map, world frame, voxel-downsampled
      map/lidar_poses.tum             poses T_world_lidar of the mapping traversal
      map/rig.yaml                    optional: camera_height_above_lidar_m (query camera's
                                      carrying height minus the mapping LiDAR's, metres)
      sequences/<name>/images/000000.png   equirect RGB frames, 6-digit index from 0
      sequences/<name>/poses_gt.tum   T_world_cam, one line per frame, in frame order
      sequences/<name>/meta.yaml      world, condition, camera model/resolution, seed

``Dataset.open`` validates all of it (missing images, bad pose lines with their line
number, an empty map, splits naming unknown sequences) and raises ``DataError`` naming the
file and the problem. Images are decoded lazily, one at a time.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import yaml
from pydantic import Field, ValidationError

from .config import StrictModel
from .errors import DataError
from .geometry import Trajectory, read_tum, write_tum

IMAGE_NAME_DIGITS = 6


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


def image_name(index: int) -> str:
    return f"{index:0{IMAGE_NAME_DIGITS}d}.png"


def _read_yaml(path: Path, model: type[StrictModel]) -> Any:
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
    """One traversal: ``len(seq)`` frames, their ground-truth poses and metadata."""

    name: str
    root: Path
    meta: SequenceMeta
    poses_gt: Trajectory

    def __len__(self) -> int:
        return len(self.poses_gt)

    def image_path(self, index: int) -> Path:
        return self.root / "images" / image_name(index)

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
            raise DataError(f"{path}: image is {bgr.shape[1]}x{bgr.shape[0]}, meta.yaml says "
                            f"{want[1]}x{want[0]}")  # fmt: skip
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    @staticmethod
    def open(root: Path) -> Sequence:
        meta = _read_yaml(root / "meta.yaml", SequenceMeta)
        poses = read_tum(root / "poses_gt.tum")
        image_dir = root / "images"
        if not image_dir.is_dir():
            raise DataError(f"{image_dir}: image folder not found")
        present = {p.name for p in image_dir.glob("*.png")}
        for i in range(len(poses)):
            if image_name(i) not in present:
                raise DataError(
                    f"{image_dir / image_name(i)}: missing image (poses_gt.tum has "
                    f"{len(poses)} poses)"
                )
        extra = len(present) - len(poses)
        if extra > 0:
            raise DataError(f"{image_dir}: {extra} more images than poses in poses_gt.tum")
        return Sequence(root.name, root, meta, poses)


@dataclass
class Dataset:
    """A validated dataset folder (see the module docstring for the layout)."""

    root: Path
    splits: Splits
    sequences: dict[str, Sequence]
    lidar_poses: Trajectory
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
        splits = _read_yaml(root / "splits.yaml", Splits)
        seq_root = root / "sequences"
        sequences = {}
        for name in [*splits.train, *splits.eval]:
            if not (seq_root / name).is_dir():
                raise DataError(f"{root / 'splits.yaml'}: sequence '{name}' not in {seq_root}")
            sequences[name] = Sequence.open(seq_root / name)
        if not (root / "map" / "map.pcd").is_file():
            raise DataError(f"{root / 'map' / 'map.pcd'}: map file not found")
        rig_path = root / "map" / "rig.yaml"
        rig = _read_yaml(rig_path, RigMeta) if rig_path.is_file() else RigMeta()
        dataset = Dataset(root, splits, sequences, read_tum(root / "map" / "lidar_poses.tum"),
                          rig)  # fmt: skip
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
        self.png_params = [cv2.IMWRITE_PNG_COMPRESSION, png_compression,
                           cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
                           cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]  # fmt: skip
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

    def finish(self, poses_gt: Trajectory) -> Path:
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
