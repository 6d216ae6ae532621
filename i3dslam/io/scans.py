"""LiDAR scans of one traversal, stored beside its images.

::

    sequences/<name>/scans/000000.npy    float32 [N, 4]: x, y, z (metres, LiDAR frame), intensity
    sequences/<name>/scans/timestamps.txt    scan times, seconds, one per line

Intensity is NaN where the recording had none. Scans are read lazily, one at a time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..dataset import IMAGE_NAME_DIGITS, read_timestamps, write_timestamps
from ..errors import DataError

SCAN_DIR = "scans"


def scan_name(index: int) -> str:
    return f"{index:0{IMAGE_NAME_DIGITS}d}.npy"


@dataclass
class ScanFolder:
    """The scans of one traversal: ``len(folder)`` scans at times ``t_sec`` ``[S]``."""

    root: Path
    t_sec: np.ndarray

    def __len__(self) -> int:
        return len(self.t_sec)

    @staticmethod
    def open(root: Path) -> ScanFolder:
        root = Path(root)
        t_sec = read_timestamps(root / "timestamps.txt")
        missing = [i for i in range(len(t_sec)) if not (root / scan_name(i)).is_file()]
        if missing:
            raise DataError(
                f"{root / scan_name(missing[0])}: missing scan "
                f"(timestamps.txt has {len(t_sec)} scans)"
            )
        return ScanFolder(root, t_sec)

    def load(self, index: int) -> np.ndarray:
        """Scan ``index`` as ``[N, 4]`` float32 (x, y, z, intensity), LiDAR frame."""
        path = self.root / scan_name(index)
        try:
            points = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: not a readable scan ({exc})") from None
        if points.ndim != 2 or points.shape[1] != 4 or points.dtype != np.float32:
            raise DataError(f"{path}: expected float32 [N, 4], got {points.dtype} {points.shape}")
        return points


class ScanWriter:
    """Writes scans one by one; ``finish`` writes their times."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.t_sec: list[float] = []

    def write(self, t_sec: float, points: np.ndarray) -> Path:
        """Append one scan ``[N, 4]`` (x, y, z, intensity) taken at ``t_sec``."""
        points = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 4)
        path = self.root / scan_name(len(self.t_sec))
        np.save(path, points, allow_pickle=False)
        self.t_sec.append(float(t_sec))
        return path

    def finish(self) -> Path:
        return write_timestamps(self.root / "timestamps.txt", np.asarray(self.t_sec))


def folder_scans(folder: ScanFolder):
    """``(t_sec, [N, 4])`` scans of ``folder`` in order, read one at a time."""
    for k, t_sec in enumerate(folder.t_sec):
        yield float(t_sec), folder.load(k)
