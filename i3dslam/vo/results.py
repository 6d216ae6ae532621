"""What the VO reports: per-frame ``FrameResult`` and per-keyframe ``Keyframe``, and their
files ``vo.tum`` (poses ``T_vo_cam``) and ``vo_keyframes.json`` (keyframes with relative
motions and covariances, segments, lost events, per-frame status)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import Trajectory, read_tum, write_tum


class TrackingStatus(StrEnum):
    INITIALIZING = "initializing"  # no map yet: looking for a two-view initialization
    TRACKING = "tracking"
    LOST = "lost"  # this frame could not be tracked; the next ones re-initialize
    SKIPPED = "skipped"  # a frozen / black frame or a bad timestamp (frame_check): no pose


@dataclass(frozen=True)
class Keyframe:
    """One keyframe as reported downstream: a value (frozen, read-only arrays).

    ``T_vo_cam`` ``[4, 4]``: pose in the VO frame of its segment (arbitrary monocular scale;
    the frame is the first keyframe of the segment). ``T_prev_cur`` ``[4, 4]``: motion from
    the previous keyframe of the same segment (None for a segment's first keyframe), with
    ``cov_prev_cur`` ``[6, 6]``: its covariance in gtsam ``Pose3`` tangent order (rotation
    rad, translation in VO units), right perturbation. Poses keep being refined while the
    keyframe is in the local bundle-adjustment window: the VO then reports a new value
    (``FrameResult.updated_keyframes``); a reported one never changes.
    ``camera_height_vo``: the camera's height above level ground in VO units (the segment's
    measured ground height) where the keyframe stands on level ground, None elsewhere
    (stairs, ramps, hills, before the height is measured, or with the height cue off): a
    carrying height in metres over it is the segment's metric scale.
    """

    kf_id: int
    frame_index: int
    t_sec: float
    segment_id: int
    T_vo_cam: np.ndarray
    n_tracked: int
    new_segment: bool
    T_prev_cur: np.ndarray | None = None
    cov_prev_cur: np.ndarray | None = None
    camera_height_vo: float | None = None

    def __post_init__(self) -> None:
        for name in ("T_vo_cam", "T_prev_cur", "cov_prev_cur"):
            value = getattr(self, name)
            if value is not None:
                value = np.array(value, dtype=np.float64)
                value.flags.writeable = False
                object.__setattr__(self, name, value)

    def to_json(self) -> dict:
        def arr(a):
            return None if a is None else np.asarray(a).tolist()

        return {
            "kf_id": self.kf_id,
            "frame_index": self.frame_index,
            "t_sec": self.t_sec,
            "segment_id": self.segment_id,
            "new_segment": self.new_segment,
            "n_tracked": self.n_tracked,
            "T_vo_cam": arr(self.T_vo_cam),
            "T_prev_cur": arr(self.T_prev_cur),
            "cov_prev_cur": arr(self.cov_prev_cur),
            "camera_height_vo": self.camera_height_vo,
        }

    @classmethod
    def from_json(cls, row: dict) -> Keyframe:
        """The inverse of ``to_json`` (rows written before ``camera_height_vo`` existed read
        with it None); raises ``KeyError`` / ``TypeError`` / ``ValueError`` on a bad row."""
        height = row.get("camera_height_vo")
        return cls(
            kf_id=int(row["kf_id"]),
            frame_index=int(row["frame_index"]),
            t_sec=float(row["t_sec"]),
            segment_id=int(row["segment_id"]),
            T_vo_cam=np.asarray(row["T_vo_cam"], dtype=np.float64).reshape(4, 4),
            n_tracked=int(row["n_tracked"]),
            new_segment=bool(row["new_segment"]),
            T_prev_cur=_matrix(row.get("T_prev_cur"), 4),
            cov_prev_cur=_matrix(row.get("cov_prev_cur"), 6),
            camera_height_vo=None if height is None else float(height),
        )


def _matrix(value, n: int) -> np.ndarray | None:
    return None if value is None else np.asarray(value, dtype=np.float64).reshape(n, n)


@dataclass
class FrameResult:
    """Outcome of ``VisualOdometry.track`` for one frame.

    ``T_vo_cam`` ``[4, 4]`` is None unless ``status`` is TRACKING (or the frame completed an
    initialization). ``keyframe`` is set when this frame became a keyframe. ``lost_reason``
    says why tracking failed (LOST frames only). ``new_keyframes``: the keyframes this frame
    created, in order (two when it completed an initialization); ``updated_keyframes``: new
    values of earlier keyframes that this frame's bundle adjustment refined.
    """

    frame_index: int
    t_sec: float
    status: TrackingStatus
    segment_id: int
    n_features: int
    n_tracked: int = 0
    T_vo_cam: np.ndarray | None = None
    keyframe: Keyframe | None = None
    lost_reason: str | None = None
    new_keyframes: tuple[Keyframe, ...] = field(default=())
    updated_keyframes: tuple[Keyframe, ...] = field(default=())


def keyframe_trajectory(keyframes: list[Keyframe], segment_id: int | None = None) -> Trajectory:
    """Keyframe poses ``T_vo_cam`` as a ``Trajectory`` (one segment, or all of them)."""
    kfs = [k for k in keyframes if segment_id is None or k.segment_id == segment_id]
    return Trajectory(
        np.array([k.t_sec for k in kfs]), np.array([k.T_vo_cam for k in kfs]).reshape(-1, 4, 4)
    )


def write_vo_results(
    out_dir: str | Path,
    keyframes: list[Keyframe],
    frames: list[FrameResult] | None = None,
    segments: dict[int, Trajectory] | None = None,
) -> Path:
    """Write ``vo.tum`` and ``vo_keyframes.json`` into ``out_dir``; returns ``out_dir``.

    ``segments`` (per segment id, every tracked frame's final pose) become ``vo.tum``;
    without them it holds the keyframe poses. ``frames`` add the per-frame status and the
    lost events. Segments have unrelated frames and scales: ``vo_keyframes.json`` lists
    each one's time span, so ``read_vo_trajectory`` can split ``vo.tum`` again.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if segments is None:
        ids = sorted({k.segment_id for k in keyframes})
        segments = {s: keyframe_trajectory(keyframes, s) for s in ids}
    segments = {s: traj for s, traj in sorted(segments.items()) if len(traj)}
    poses = [traj.T_world_cam for traj in segments.values()]
    write_tum(
        out_dir / "vo.tum",
        Trajectory(
            np.concatenate([traj.t_sec for traj in segments.values()] or [np.zeros(0)]),
            np.concatenate(poses or [np.zeros((0, 4, 4))]),
        ),
    )
    payload = {
        "frame": "T_vo_cam; one VO frame and scale per segment",
        "covariance_order": "gtsam Pose3 tangent (rx, ry, rz, tx, ty, tz), right perturbation",
        "segments": [
            {
                "segment_id": s,
                "t_start_sec": float(traj.t_sec[0]),
                "t_end_sec": float(traj.t_sec[-1]),
                "n_poses": len(traj),
                "n_keyframes": sum(k.segment_id == s for k in keyframes),
            }
            for s, traj in segments.items()
        ],
        "lost_events": [
            {"frame_index": f.frame_index, "t_sec": f.t_sec, "reason": f.lost_reason}
            for f in frames or []
            if f.status is TrackingStatus.LOST
        ],
        "frames_columns": [
            "frame_index",
            "t_sec",
            "status",
            "segment_id",
            "n_features",
            "n_tracked",
        ],
        "frames": [
            [f.frame_index, f.t_sec, f.status.value, f.segment_id, f.n_features, f.n_tracked]
            for f in frames or []
        ],
        "keyframes": [k.to_json() for k in keyframes],
    }
    (out_dir / "vo_keyframes.json").write_text(json.dumps(payload, indent=1))
    return out_dir


def read_vo_keyframes(run_dir: str | Path) -> list[Keyframe]:
    """The keyframes of a run folder's ``vo_keyframes.json``, in kf_id order."""
    path = Path(run_dir) / "vo_keyframes.json"
    if not path.is_file():
        raise DataError(f"{path}: file not found (not a VO run folder?)")
    try:
        rows = json.loads(path.read_text())["keyframes"]
        return [Keyframe.from_json(row) for row in rows]
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: malformed VO keyframes ({exc!r})") from None


def read_vo_trajectory(run_dir: str | Path) -> tuple[Trajectory, np.ndarray]:
    """``vo.tum`` of a run folder and the segment id ``[N]`` of each pose."""
    run_dir = Path(run_dir)
    traj = read_tum(run_dir / "vo.tum")
    path = run_dir / "vo_keyframes.json"
    if not path.is_file():
        raise DataError(f"{path}: file not found (not a VO run folder?)")
    try:
        spans = json.loads(path.read_text())["segments"]
        segment_ids = np.full(len(traj), -1)
        for span in spans:
            inside = (traj.t_sec >= span["t_start_sec"] - 1e-6) & (
                traj.t_sec <= span["t_end_sec"] + 1e-6
            )
            segment_ids[inside] = int(span["segment_id"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: malformed VO results ({exc!r})") from None
    if (segment_ids < 0).any():
        raise DataError(f"{path}: {(segment_ids < 0).sum()} poses of vo.tum in no segment")
    return traj, segment_ids
