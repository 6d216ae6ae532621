"""Geometric conventions used everywhere in i3dslam, defined once.

Frames
------
* **World frame**: metric, right-handed, ``z`` up (gravity along ``-z``).
* **Camera frame**: COLMAP convention, ``x`` right, ``y`` down, ``z`` forward.
* **Poses** are 4x4 float64 arrays named ``T_a_b``: they map points from frame ``b`` to
  frame ``a`` (``p_a = T_a_b @ p_b``). The trajectory of a camera is ``T_world_cam``.

Equirectangular images (identical to pycolmap's ``EQUIRECTANGULAR`` camera)
-----------------------------------------------------------------------------
For a ``W x H`` image and a bearing ``(x, y, z)`` in the camera frame::

    lon = atan2(x, z)              # 0 straight ahead, +pi/2 to the right, +-pi behind
    lat = atan2(-y, hypot(x, z))   # +pi/2 straight up
    u = W * (0.5 + lon / (2 pi))   # continuous column; the seam u = 0 = W is straight behind
    v = H * (0.5 - lat / pi)       # continuous row; v = 0 is the zenith

Pixel ``(row i, col j)`` covers ``[j, j+1) x [i, i+1)``; its centre is ``(j + 0.5, i + 0.5)``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import DataError

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------- equirect


def bearing_to_lonlat(bearings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit or non-unit bearings ``[..., 3]`` (camera frame) -> ``(lon_rad, lat_rad)``."""
    x, y, z = bearings[..., 0], bearings[..., 1], bearings[..., 2]
    return np.arctan2(x, z), np.arctan2(-y, np.hypot(x, z))


def lonlat_to_bearing(lon_rad: np.ndarray, lat_rad: np.ndarray) -> np.ndarray:
    """``(lon_rad, lat_rad)`` of any equal shape -> unit bearings ``[..., 3]``."""
    cos_lat = np.cos(lat_rad)
    return np.stack(
        [cos_lat * np.sin(lon_rad), -np.sin(lat_rad), cos_lat * np.cos(lon_rad)], axis=-1
    )


def bearing_to_pixel(bearings: np.ndarray, width: int, height: int) -> np.ndarray:
    """Bearings ``[..., 3]`` -> continuous equirect pixel coordinates ``[..., 2]`` = (u, v).

    ``u`` lies in ``[0, W)`` (wrapped), ``v`` in ``[0, H]``.
    """
    lon, lat = bearing_to_lonlat(bearings)
    u = np.mod(width * (0.5 + lon / (2.0 * np.pi)), width)
    v = height * (0.5 - lat / np.pi)
    return np.stack([u, v], axis=-1)


def pixel_to_bearing(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    """Continuous pixel coordinates ``[..., 2]`` = (u, v) -> unit bearings ``[..., 3]``."""
    lon = (pixels[..., 0] / width - 0.5) * 2.0 * np.pi
    lat = (0.5 - pixels[..., 1] / height) * np.pi
    return lonlat_to_bearing(lon, lat)


def pixel_index(bearings: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Bearings ``[..., 3]`` -> integer ``(row, col)`` of the pixel each falls in (clipped)."""
    uv = bearing_to_pixel(bearings, width, height)
    col = np.minimum(uv[..., 0].astype(np.int64), width - 1)
    row = np.clip(uv[..., 1].astype(np.int64), 0, height - 1)
    return row, col


def equirect_bearing_grid(width: int, height: int) -> np.ndarray:
    """Unit bearings at every pixel centre, ``[H, W, 3]`` float64 (camera frame)."""
    cols = np.arange(width, dtype=np.float64) + 0.5
    rows = np.arange(height, dtype=np.float64) + 0.5
    uu, vv = np.meshgrid(cols, rows)
    return pixel_to_bearing(np.stack([uu, vv], axis=-1), width, height)


def latitude_mask(width: int, height: int, max_abs_lat_deg: float) -> np.ndarray:
    """``[H, W]`` bool mask, True where ``|lat| <= max_abs_lat_deg`` (masks the poles)."""
    rows = np.arange(height, dtype=np.float64) + 0.5
    lat_deg = np.degrees((0.5 - rows / height) * np.pi)
    return np.repeat((np.abs(lat_deg) <= max_abs_lat_deg)[:, None], width, axis=1)


# --------------------------------------------------------------------------- poses


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotation ``[3, 3]`` and translation ``[3]`` -> pose ``[4, 4]`` float64."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of one pose ``[4, 4]`` or a stack ``[N, 4, 4]`` of rigid poses."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T, dtype=np.float64)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Apply ``T_a_b`` ``[4, 4]`` to points ``[N, 3]`` in frame b -> points ``[N, 3]`` in a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def rotation_about_z(angle_rad: float) -> np.ndarray:
    """``[3, 3]`` rotation by ``angle_rad`` counter-clockwise about ``+z`` (seen from above)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def R_world_cam_from_yaw_pitch_roll(
    yaw_rad: float, pitch_rad: float, roll_rad: float
) -> np.ndarray:
    """Camera orientation in the world from heading angles.

    ``yaw`` is the heading of the optical axis (``z_cam``) measured counter-clockwise from
    world ``+x`` about world ``+z``; ``pitch`` tilts the optical axis up; ``roll`` turns the
    camera clockwise about its optical axis as seen from behind. All zero: looking along
    world ``+x``, image up = world up.
    """
    # Level camera looking along +x: x_cam = -y_world, y_cam = -z_world, z_cam = +x_world.
    R_level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    R_yaw = Rotation.from_euler("z", yaw_rad).as_matrix()
    # Intrinsic: pitch about x_cam (up is -y_cam), then roll about the optical axis.
    R_pitch_roll = Rotation.from_euler("XZ", [pitch_rad, roll_rad]).as_matrix()
    return R_yaw @ R_level @ R_pitch_roll


def yaw_of_R_world_cam(R_world_cam: np.ndarray) -> float | np.ndarray:
    """Heading (rad) of the optical axis projected on the world's horizontal plane: the yaw
    of ``T_world_cam`` counter-clockwise from world ``+x`` about world ``+z`` (the one yaw
    convention: priors, their factors and the heading error use it). ``[3, 3]`` -> float,
    ``[N, 3, 3]`` -> ``[N]``."""
    z_axis = np.asarray(R_world_cam)[..., :3, 2]
    yaw = np.arctan2(z_axis[..., 1], z_axis[..., 0])
    return float(yaw) if yaw.ndim == 0 else yaw


def wrap_angle_rad(angle_rad):
    """Angle(s) wrapped to ``[-pi, pi)``."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def pose_from_tum_row(row: np.ndarray) -> np.ndarray:
    """TUM values ``[tx, ty, tz, qx, qy, qz, qw]`` -> pose ``[4, 4]``."""
    return make_pose(Rotation.from_quat(row[3:7]).as_matrix(), row[:3])


def tum_rows_from_poses(T: np.ndarray) -> np.ndarray:
    """Poses ``[N, 4, 4]`` -> TUM values ``[N, 7]`` = (tx, ty, tz, qx, qy, qz, qw)."""
    quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # (x, y, z, w)
    quat *= np.where(quat[:, 3:4] < 0.0, -1.0, 1.0)  # canonical sign: qw >= 0
    return np.concatenate([T[:, :3, 3], quat], axis=1)


# --------------------------------------------------------------------------- trajectories


@dataclass
class Trajectory:
    """Timestamped poses: ``t_sec`` ``[N]`` and ``T_world_cam`` ``[N, 4, 4]`` float64."""

    t_sec: np.ndarray
    T_world_cam: np.ndarray

    def __post_init__(self) -> None:
        self.t_sec = np.asarray(self.t_sec, dtype=np.float64).reshape(-1)
        self.T_world_cam = np.asarray(self.T_world_cam, dtype=np.float64).reshape(-1, 4, 4)
        if len(self.t_sec) != len(self.T_world_cam):
            raise ValueError(f"{len(self.t_sec)} timestamps but {len(self.T_world_cam)} poses")

    def __len__(self) -> int:
        return len(self.t_sec)

    @property
    def positions_xyz(self) -> np.ndarray:
        """Camera centres in the world, ``[N, 3]``."""
        return self.T_world_cam[:, :3, 3]

    def path_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.positions_xyz, axis=0), axis=1).sum())

    def to_evo(self):
        """As an ``evo.core.trajectory.PoseTrajectory3D``."""
        from evo.core.trajectory import PoseTrajectory3D

        rows = tum_rows_from_poses(self.T_world_cam)
        quat_wxyz = rows[:, [6, 3, 4, 5]]
        return PoseTrajectory3D(
            positions_xyz=rows[:, :3], orientations_quat_wxyz=quat_wxyz, timestamps=self.t_sec
        )


def write_tum(path: str | Path, traj: Trajectory) -> Path:
    """Write ``t x y z qx qy qz qw`` lines (readable by ``evo_ape tum`` unchanged)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = tum_rows_from_poses(traj.T_world_cam)
    lines = [f"{t:.6f} " + " ".join(f"{x:.9f}" for x in row) for t, row in zip(traj.t_sec, rows)]
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    return path


def read_numeric_rows(
    path: Path, n_fields: int, kind: str, what: str = "poses", hints: dict[int, str] | None = None
) -> tuple[np.ndarray, list[int]]:
    """Parse a whitespace- or comma-separated numeric file into ``[N, n_fields]`` float64 plus
    each row's line number; errors name the file and line.

    Accepted as other tools write them: ``#`` comments, blank lines, CRLF line ends, a UTF-8
    byte-order mark, and one column-name line before the first row (a CSV header).
    ``hints`` adds a sentence to the error for a known wrong field count.
    """
    if not path.is_file():
        raise DataError(f"{path}: {kind} file not found")
    rows, line_numbers = [], []
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text {kind} file") from None
    for line_no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.replace(",", " ").split()
        if not rows and not any(_is_number(f) for f in fields):
            log.info("%s:%d: column names, not numbers: skipped", path, line_no)
            continue
        if len(fields) != n_fields:
            hint = (hints or {}).get(len(fields), "")
            raise DataError(
                f"{path}:{line_no}: expected {n_fields} numbers in a {kind} line, "
                f"found {len(fields)}{hint}"
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise DataError(f"{path}:{line_no}: non-numeric value in {kind} line") from None
        if not np.all(np.isfinite(values)):
            raise DataError(f"{path}:{line_no}: non-finite value in {kind} line")
        rows.append(values)
        line_numbers.append(line_no)
    if not rows:
        raise DataError(f"{path}: {kind} file has no {what}")
    return np.asarray(rows, dtype=np.float64), line_numbers


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def _check_increasing(path: Path, t_sec: np.ndarray, line_numbers: list[int]) -> None:
    bad = np.flatnonzero(np.diff(t_sec) <= 0.0)
    if len(bad):
        raise DataError(
            f"{path}:{line_numbers[bad[0] + 1]}: timestamp {t_sec[bad[0] + 1]} does not "
            f"increase (previous {t_sec[bad[0]]})"
        )


# Unix time in nanoseconds (EuRoC, ORB-SLAM3's EuRoC output) is >= 1e17 from 1973 on; as
# seconds that would be 3 billion years
NANOSECOND_TIMES_FROM = 1e17


def _tum_seconds(path: Path, rows: np.ndarray, line_numbers: list[int]) -> np.ndarray:
    """TUM rows with times in seconds: nanosecond times converted, rows repeating the previous
    line exactly (time and pose) dropped; a repeated time with another pose -> ``DataError``."""
    if rows[0, 0] >= NANOSECOND_TIMES_FROM:
        log.warning("%s: timestamps are Unix nanoseconds: converted to seconds", path)
        rows = rows.copy()
        rows[:, 0] *= 1e-9
    repeat = np.flatnonzero(np.diff(rows[:, 0]) == 0.0) + 1
    if not len(repeat):
        return rows
    differs = np.abs(rows[repeat, 1:] - rows[repeat - 1, 1:]).max(axis=1) > 1e-9
    if differs.any():
        k = repeat[np.flatnonzero(differs)[0]]
        raise DataError(
            f"{path}:{line_numbers[k]}: timestamp {rows[k, 0]} does not increase: it "
            f"repeats line {line_numbers[k - 1]} with another pose"
        )
    log.warning("%s: %d lines repeat the previous line: dropped", path, len(repeat))
    for k in repeat[::-1]:
        del line_numbers[k]
    return np.delete(rows, repeat, axis=0)


_TUM_HINTS = {
    17: " (a EuRoC ground-truth data.csv? `evo_traj euroc data.csv --save_as_tum` converts it)",
    12: " (a KITTI pose file? it is read where KITTI poses are accepted)",
}


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory ``t x y z qx qy qz qw``, validating every line (errors name file
    and line number). Nanosecond times are converted to seconds and exact duplicate lines
    dropped, both with a warning (``_tum_seconds``)."""
    path = Path(path)
    rows, line_numbers = read_numeric_rows(path, 8, "TUM trajectory", hints=_TUM_HINTS)
    quat_norm = np.linalg.norm(rows[:, 4:8], axis=1)
    bad = np.flatnonzero(np.abs(quat_norm - 1.0) > 1e-2)
    if len(bad):
        raise DataError(
            f"{path}:{line_numbers[bad[0]]}: quaternion norm {quat_norm[bad[0]]:.4f} is not 1"
        )
    rows = _tum_seconds(path, rows, line_numbers)
    _check_increasing(path, rows[:, 0], line_numbers)
    R = Rotation.from_quat(rows[:, 4:8]).as_matrix()
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = rows[:, 1:4]
    return Trajectory(rows[:, 0], T)


def write_kitti(path: str | Path, T_world_cam: np.ndarray) -> Path:
    """Write KITTI poses: the top 3x4 block of each pose, row-major, one pose per line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = np.asarray(T_world_cam)[:, :3, :4].reshape(-1, 12)
    path.write_text("".join(" ".join(f"{x:.9e}" for x in r) + "\n" for r in rows))
    return path


def read_kitti(path: str | Path) -> np.ndarray:
    """Read KITTI poses -> ``[N, 4, 4]``; rotations must be orthonormal (checked per line)."""
    path = Path(path)
    rows, line_numbers = read_numeric_rows(path, 12, "KITTI pose")
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :4] = rows.reshape(-1, 3, 4)
    err = np.abs(np.einsum("nij,nkj->nik", T[:, :3, :3], T[:, :3, :3]) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(err > 1e-3)
    if len(bad):
        raise DataError(f"{path}:{line_numbers[bad[0]]}: rotation block is not orthonormal")
    return T


# LiDAR frame (x forward, y left, z up) -> camera frame (x right, y down, z forward): the
# columns are the camera axes expressed in the LiDAR frame. T_world_cam = T_world_lidar @ T.
R_LIDAR_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_LIDAR_CAM = make_pose(R_LIDAR_CAM, np.zeros(3))
