"""Position priors: the ``priors.txt`` file format and time matching.

File format: one prior per line, ``t_sec x_m y_m z_m sigma_m`` (map frame, whitespace or
comma separated); blank lines and lines starting with ``#`` are ignored. Timestamps need not
be sorted; sigma must be positive and every value finite. Errors name the file and line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import read_numeric_rows
from ..timesync import nearest_in_time


@dataclass
class PriorSet:
    """``t_sec`` ``[N]``, ``position_world_m`` ``[N, 3]`` (map frame), ``sigma_m`` ``[N]``."""

    t_sec: np.ndarray
    position_world_m: np.ndarray
    sigma_m: np.ndarray

    def __post_init__(self) -> None:
        self.t_sec = np.asarray(self.t_sec, dtype=np.float64).reshape(-1)
        self.position_world_m = np.asarray(self.position_world_m, dtype=np.float64).reshape(-1, 3)
        self.sigma_m = np.asarray(self.sigma_m, dtype=np.float64).reshape(-1)
        if not len(self.t_sec) == len(self.position_world_m) == len(self.sigma_m):
            raise ValueError("t_sec, position_world_m and sigma_m differ in length")

    def __len__(self) -> int:
        return len(self.t_sec)


def read_priors(path: str | Path) -> PriorSet:
    """Read a priors file (format in the module docstring); raises ``DataError`` naming the line."""
    path = Path(path)
    data, line_numbers = read_numeric_rows(path, 5, "priors (t x y z sigma_m)", what="priors")
    bad = np.flatnonzero(data[:, 4] <= 0.0)
    if len(bad):
        raise DataError(
            f"{path}:{line_numbers[bad[0]]}: sigma_m must be positive, got {data[bad[0], 4]}"
        )
    return PriorSet(data[:, 0], data[:, 1:4], data[:, 4])


def write_priors(path: str | Path, priors: PriorSet) -> Path:
    """Write ``priors`` in the format ``read_priors`` reads; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# t_sec x_m y_m z_m sigma_m (map frame)"]
    for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m):
        lines.append(f"{t:.6f} {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {s:.4f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def match_priors(
    t_odom_sec: np.ndarray, t_prior_sec: np.ndarray, tolerance_sec: float
) -> np.ndarray:
    """Index ``[M]`` of the nearest odometry time for each prior, -1 beyond ``tolerance_sec``
    (``i3dslam.timesync.nearest_in_time``: evo's association).

    ``t_odom_sec`` ``[N]`` must be increasing.
    """
    return nearest_in_time(t_odom_sec, t_prior_sec, tolerance_sec)
