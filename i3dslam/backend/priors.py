"""Position priors: the ``priors.txt`` file format and time matching.

File format: one prior per line, ``t_sec x_m y_m z_m sigma_m`` (map frame, whitespace or
comma separated), optionally followed by ``yaw_rad sigma_yaw_rad``: the camera's map-frame
yaw (``geometry.yaw_of_R_world_cam``) and its sigma; every line of a file has the same
number of columns, and ``sigma_yaw_rad`` 0 marks a prior without a yaw. Blank lines and
lines starting with ``#`` are ignored. Timestamps need not be sorted; sigmas must be
positive and every value finite. Errors name the file and line.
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
    """``t_sec`` ``[N]``, ``position_world_m`` ``[N, 3]`` (map frame), ``sigma_m`` ``[N]``;
    ``yaw_world_rad`` / ``sigma_yaw_rad`` ``[N]`` (NaN where a prior has no yaw; all NaN
    when not given)."""

    t_sec: np.ndarray
    position_world_m: np.ndarray
    sigma_m: np.ndarray
    yaw_world_rad: np.ndarray | None = None
    sigma_yaw_rad: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.t_sec = np.asarray(self.t_sec, dtype=np.float64).reshape(-1)
        self.position_world_m = np.asarray(self.position_world_m, dtype=np.float64).reshape(-1, 3)
        self.sigma_m = np.asarray(self.sigma_m, dtype=np.float64).reshape(-1)
        n = len(self.t_sec)
        for name in ("yaw_world_rad", "sigma_yaw_rad"):
            value = getattr(self, name)
            value = np.full(n, np.nan) if value is None else np.asarray(value, dtype=np.float64)
            setattr(self, name, value.reshape(-1))
        lengths = {len(self.position_world_m), len(self.sigma_m), len(self.yaw_world_rad)}
        if lengths | {len(self.sigma_yaw_rad)} != {n}:
            raise ValueError("t_sec, position_world_m, sigma_m and the yaws differ in length")

    def __len__(self) -> int:
        return len(self.t_sec)

    @property
    def has_yaw(self) -> np.ndarray:
        """``[N]`` bool: the priors with a yaw."""
        return np.isfinite(self.yaw_world_rad) & (np.nan_to_num(self.sigma_yaw_rad) > 0)

    def yaw_of(self, i: int) -> tuple[float | None, float | None]:
        """Prior ``i``'s ``(yaw_world_rad, sigma_yaw_rad)``, ``(None, None)`` without one."""
        if not self.has_yaw[i]:
            return None, None
        return float(self.yaw_world_rad[i]), float(self.sigma_yaw_rad[i])


def read_priors(path: str | Path) -> PriorSet:
    """Read a priors file (format in the module docstring); raises ``DataError`` naming the line."""
    path = Path(path)
    n_fields = 7 if _first_row_fields(path) == 7 else 5
    kind = (
        "priors (t x y z sigma_m yaw_rad sigma_yaw_rad)"
        if n_fields == 7
        else ("priors (t x y z sigma_m)")
    )
    data, line_numbers = read_numeric_rows(path, n_fields, kind, what="priors")
    bad = np.flatnonzero(data[:, 4] <= 0.0)
    if len(bad):
        raise DataError(
            f"{path}:{line_numbers[bad[0]]}: sigma_m must be positive, got {data[bad[0], 4]}"
        )
    if n_fields == 5:
        return PriorSet(data[:, 0], data[:, 1:4], data[:, 4])
    bad = np.flatnonzero(data[:, 6] < 0.0)
    if len(bad):
        raise DataError(
            f"{path}:{line_numbers[bad[0]]}: sigma_yaw_rad must be positive (0: no yaw), "
            f"got {data[bad[0], 6]}"
        )
    none = data[:, 6] == 0.0
    yaw, sigma_yaw = np.where(none, np.nan, data[:, 5]), np.where(none, np.nan, data[:, 6])
    return PriorSet(data[:, 0], data[:, 1:4], data[:, 4], yaw, sigma_yaw)


def _first_row_fields(path: Path) -> int | None:
    """Number of fields of the file's first data line (None: no such line or no file)."""
    if not path.is_file():
        return None
    try:
        with path.open() as f:
            for line in f:
                stripped = line.strip()
                if stripped and not stripped.startswith("#"):
                    return len(stripped.replace(",", " ").split())
    except UnicodeDecodeError:
        return None
    return None


def write_priors(path: str | Path, priors: PriorSet) -> Path:
    """Write ``priors`` in the format ``read_priors`` reads; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with_yaw = bool(priors.has_yaw.any())
    lines = ["# t_sec x_m y_m z_m sigma_m (map frame)"]
    if with_yaw:
        lines = ["# t_sec x_m y_m z_m sigma_m yaw_rad sigma_yaw_rad (map frame; 0: no yaw)"]
    for i, (t, p, s) in enumerate(zip(priors.t_sec, priors.position_world_m, priors.sigma_m)):
        line = f"{t:.6f} {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {s:.4f}"
        if with_yaw:
            yaw, sigma_yaw = priors.yaw_of(i)
            line += " 0 0" if yaw is None else f" {yaw:.6f} {sigma_yaw:.6f}"
        lines.append(line)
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
