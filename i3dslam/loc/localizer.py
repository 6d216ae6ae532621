"""Online localization of a 360-degree camera in a prior map: ``Localizer.step(image, t_sec)``.

One frame's path, short and forward::

    image -> VO -> (keyframe?) descriptor -> retrieval -> factors -> iSAM2 update -> pose

* **VO** tracks every frame (``VisualOdometry.track``); only keyframes reach the back end.
* **Descriptor** (i3dLoc, batch 1) of every ``every_n_keyframes``-th keyframe image.
* **Retrieval** (``Retriever``, ``retriever.py``) against the ``MapDatabase``: *global* (the
  default ``search``), or with ``search: local`` within a search radius of the back end's
  predicted position when the keyframe's segment is aligned to the map, or of a
  constant-velocity guess from the last online poses when a new segment starts shortly after
  a loss (``bridge_*``), global otherwise and again when nothing near is confident;
  re-ranked by range NCC; the best candidate becomes a map-frame position prior with a sigma
  from its confidence.
* **Back end** (``FusionBackend``): the VO's new keyframes (values, ``FrameResult.
  new_keyframes``) and the prior enter the Sim(3) graph; one iSAM2 update; the keyframe's
  pose ``T_world_cam`` (metric, map frame) is read.

A non-keyframe is localized from its reference keyframe (the segment's latest keyframe, when
localized): ``T_world_cam = T_world_kf * T_kf_cam`` with VO's relative motion ``T_kf_cam``
scaled to metres by the back end's ``metres_per_unit`` of that keyframe (the scale of its
Sim(3) estimate: the one definition, online and smoothed). Frames of a segment that is not
aligned yet, and LOST or initializing frames, get no pose: none is invented.

``trajectories()`` gives the **online** trajectory (each frame's pose when it was processed,
what a robot acting on it had), the **smoothed** one (every frame re-anchored at the end to
its reference keyframe's final estimate, with that keyframe's estimated scale, as a SLAM
system reports after its last optimization), the back end's keyframes and the VO's own
results; ``summary()`` the run's counters.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..backend import FusionBackend, PositionPrediction, get_backend
from ..errors import DataError
from ..geometry import Trajectory, invert_pose, yaw_of_R_world_cam
from ..models.base import DescriptorModel
from ..vo import FrameResult, Keyframe, TrackingStatus, VisualOdometry, get_visual_odometry
from .config import LocalizeConfig
from .database import MapDatabase
from .map_scale import MapScale
from .repeated_match import RepeatedMatches
from .retriever import Prior, RetrievalInfo, Retriever
from .yaw_confirm import YawConfirmer

logger = logging.getLogger(__name__)

STAGES = ("vo", "descriptor", "retrieval", "backend")
BRIDGE_FIXES = 20  # online poses behind the constant-velocity guess after a loss
BRIDGE_MIN_SPEED_MPS = 0.2  # below this the speed before a loss gives no scale
BRIDGE_MIN_PATH_SEC = 0.5  # the new segment's VO path the speed scale needs


@dataclass
class StepResult:
    """Outcome of ``Localizer.step`` for one frame.

    ``vo``: VO's report (status, segment, ``T_vo_cam``, the keyframe when the frame became
    one, why tracking was lost). ``retrieval`` is set when the map was queried.
    ``T_world_cam`` ``[4, 4]`` (metric, map frame) is None when the frame is not localized.
    ``timing_ms``: milliseconds per stage (``STAGES``: vo, descriptor, retrieval, backend).
    ``ref_kf_id`` / ``T_ref_cam`` ``[4, 4]`` (VO units): the tracked frame's reference keyframe
    and its motion from it (identity for a keyframe).
    """

    frame_index: int
    t_sec: float
    vo: FrameResult
    retrieval: RetrievalInfo | None = None
    T_world_cam: np.ndarray | None = None
    timing_ms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    ref_kf_id: int | None = None
    T_ref_cam: np.ndarray | None = None

    @property
    def vo_status(self) -> TrackingStatus:
        return self.vo.status

    @property
    def keyframe(self) -> Keyframe | None:
        return self.vo.keyframe

    @property
    def localized(self) -> bool:
        return self.T_world_cam is not None

    @property
    def total_ms(self) -> float:
        return float(sum(self.timing_ms.values()))


@dataclass(frozen=True)
class LocalizerTrajectories:
    """What a localizer run produced: ``online`` (each localized frame's pose as output),
    ``smoothed`` (every frame at its reference keyframe's final estimate), ``keyframes`` (the
    back end's final keyframe estimates), all map frame, metres, time order; and the VO's
    own ``vo_segments`` (tracked frames per segment, ``T_vo_cam``) and ``vo_keyframes`` (the
    latest value of every keyframe)."""

    online: Trajectory
    smoothed: Trajectory
    keyframes: Trajectory
    vo_segments: dict[int, Trajectory]
    vo_keyframes: tuple[Keyframe, ...]


class Localizer:
    """Localizes the frames of one camera, one ``step`` per frame, in time order."""

    def __init__(
        self,
        vo: VisualOdometry,
        retriever: Retriever,
        backend: FusionBackend,
        every_n_keyframes: int = 1,
        camera_height_m: float | None = None,
        yaw_confirmer: YawConfirmer | None = None,
    ) -> None:
        model = retriever.model
        if model.height != model.width:  # image_input squeezes the equirect to a square
            raise DataError(f"image inputs are square, model wants {model.height}x{model.width}")
        self.vo, self.retriever, self.backend = vo, retriever, backend
        self.every_n_keyframes = every_n_keyframes
        self._frame_index = -1
        self._keyframes: dict[int, Keyframe] = {}  # latest value of every VO keyframe
        self._frames: list[tuple[float, int | None, np.ndarray | None, np.ndarray | None]] = []
        self._keyframes_since_query = every_n_keyframes - 1  # query the first one
        self._ref: Keyframe | None = None  # latest keyframe of the current segment
        self._T_world_ref: np.ndarray | None = None  # its pose when it was localized
        self._scale_ref = 1.0  # its metres per VO unit (the back end's) when localized
        self.camera_height_m = camera_height_m  # metres above the ground (None: unknown)
        self._recent_fixes: list[tuple[float, np.ndarray]] = []  # (t_sec, centre) online
        self._height_vo: dict[int, float | None] = {}  # VO segment -> latest camera height
        self._segment_path: dict[int, list[tuple[float, np.ndarray]]] = {}  # (t, centre VO)
        self._segment_keyframes: dict[int, int] = {}  # VO segment -> its keyframes so far
        self.yaw_confirmer = yaw_confirmer  # vets the yaws of unaligned segments (None: off)
        # the n-th prior in a row from one map keyframe: its yaw sigma (and position sigma)
        # x sqrt(n) (None: "independent")
        repeated = retriever.config.repeated_match
        self.repeats = (
            None if repeated == "independent" else RepeatedMatches(repeated == "yaw_and_position")
        )

    def step(self, image_rgb: np.ndarray, t_sec: float) -> StepResult:
        """Localize one ``[H, W, 3]`` uint8 RGB frame taken at ``t_sec``."""
        result = self._step(image_rgb, t_sec)
        self._frames.append((t_sec, result.ref_kf_id, result.T_ref_cam, result.T_world_cam))
        if result.T_world_cam is not None:
            self._recent_fixes = [*self._recent_fixes[-(BRIDGE_FIXES - 1) :]]
            self._recent_fixes.append((t_sec, result.T_world_cam[:3, 3].copy()))
        return result

    def _step(self, image_rgb: np.ndarray, t_sec: float) -> StepResult:
        self._frame_index += 1
        t0 = time.perf_counter()
        frame = self.vo.track(image_rgb, t_sec)  # track
        result = StepResult(self._frame_index, t_sec, frame)
        result.timing_ms["vo"] = _ms_since(t0)
        self._keyframes.update((k.kf_id, k) for k in frame.updated_keyframes)
        self._note_heights(frame.updated_keyframes)
        if frame.status is not TrackingStatus.TRACKING:
            self._ref, self._T_world_ref = None, None
            return result
        kf = frame.keyframe
        if kf is not None:
            self._add_keyframes(frame, image_rgb, result)  # retrieval, factors, iSAM2
        if self._ref is None or self._ref.segment_id != frame.segment_id:
            return result
        result.ref_kf_id = self._ref.kf_id
        if kf is not None:
            result.T_ref_cam = np.eye(4)
            result.T_world_cam = self._T_world_ref
            return result
        result.T_ref_cam = invert_pose(self._ref.T_vo_cam) @ frame.T_vo_cam
        if self._T_world_ref is not None:  # compose with VO's motion since the keyframe
            T_ref_cam = result.T_ref_cam.copy()
            T_ref_cam[:3, 3] *= self._scale_ref
            result.T_world_cam = self._T_world_ref @ T_ref_cam
        return result

    # ------------------------------------------------------------------ results

    def trajectories(self) -> LocalizerTrajectories:
        """Everything the run produced so far (see ``LocalizerTrajectories``)."""
        online = [(t, T) for t, _, _, T in self._frames if T is not None]
        return LocalizerTrajectories(
            online=Trajectory(
                np.array([t for t, _ in online]), np.array([T for _, T in online]).reshape(-1, 4, 4)
            ),
            smoothed=self._smoothed(),
            keyframes=self.backend.trajectory()[0],
            vo_segments=self.vo.segment_trajectories(),
            vo_keyframes=tuple(self._keyframes[k] for k in sorted(self._keyframes)),
        )

    def summary(self) -> dict:
        """Counters of the run: frames, keyframes, frames skipped at the input (frozen, black,
        bad timestamp), the back end's prior statistics and the metres per VO unit of each
        segment's alignment."""
        return {
            "n_frames": len(self._frames),
            "n_keyframes": len(self._keyframes),
            "n_skipped_frames": self.vo.frame_check.summary(),
            "backend": dataclasses.asdict(self.backend.stats),
            "scale_per_segment": self.backend.alignment_scales(),
        }

    def _smoothed(self) -> Trajectory:
        """Every frame whose reference keyframe the back end has localized, at that
        keyframe's *final* estimate composed with the frame's VO motion from it (scaled by
        the keyframe's estimated metres per VO unit); map frame, time order."""
        final = self.backend.estimate_with_scale()
        t_sec, poses = [], []
        for t, ref_kf_id, T_ref_cam, _ in self._frames:
            if ref_kf_id is None or ref_kf_id not in final:
                continue
            T_world_kf, scale = final[ref_kf_id]
            T_ref_cam = T_ref_cam.copy()
            T_ref_cam[:3, 3] *= scale
            t_sec.append(t)
            poses.append(T_world_kf @ T_ref_cam)
        return Trajectory(np.array(t_sec), np.array(poses).reshape(-1, 4, 4))

    # ------------------------------------------------------------------ keyframes

    def _add_keyframes(self, frame: FrameResult, image_rgb: np.ndarray, result: StepResult):
        """Hand the frame's new keyframes to the back end (an initialization makes two: the
        first joins without a prior), query the map for the last, update the graph and read
        its pose."""
        t0 = time.perf_counter()
        for kf in frame.new_keyframes:
            self._keyframes[kf.kf_id] = kf
            self._add_to_backend(kf)
        backend_ms = _ms_since(t0)
        kf = frame.keyframe
        self._keyframes_since_query += 1
        if self._keyframes_since_query >= self.every_n_keyframes:
            self._keyframes_since_query = 0
            result.retrieval = self._query(kf.kf_id, image_rgb, result.timing_ms)
        t0 = time.perf_counter()
        prior = None if result.retrieval is None else result.retrieval.prior
        ref = self._ref  # the segment's previous keyframe, localized: aligned
        aligned = ref is not None and ref.segment_id == kf.segment_id
        aligned = aligned and self._T_world_ref is not None
        if prior is not None and self.yaw_confirmer is not None:
            prior = self.yaw_confirmer.check(kf.segment_id, kf.T_vo_cam[:3, :3], prior, aligned)
        if prior is not None:
            prior = self._check_map_fit(kf.kf_id, prior, aligned)
        if prior is not None and self.repeats is not None:
            prior = self.repeats.discount(kf.segment_id, prior)
        if result.retrieval is not None and prior is not result.retrieval.prior:
            result.retrieval = dataclasses.replace(result.retrieval, prior=prior)  # what is used
        if prior is not None:
            self.backend.add_prior(
                kf.kf_id,
                prior.position_world_m,
                prior.sigma_m,
                prior.yaw_world_rad,
                prior.sigma_yaw_rad,
            )
        self.backend.update()  # iSAM2
        self._ref = kf
        self._T_world_ref = self.backend.pose(kf.kf_id)
        if self._T_world_ref is not None:
            self._scale_ref = self.backend.metres_per_unit(kf.kf_id)
        result.timing_ms["backend"] = backend_ms + _ms_since(t0)

    def _check_map_fit(self, kf_id: int, prior: Prior, aligned: bool) -> Prior | None:
        """The VO points keyframe ``kf_id`` sees against the range image of the map keyframe
        its ``prior`` came from, turned by the prior's yaw (``Retriever.map_scale``). Where
        they do not fit (``max_spread_log``: a range match at another place) the prior is
        dropped (``drop_unfit``) or loses its yaw; where they do and the segment is not
        ``aligned`` yet, their scale goes to the back end (what lets one prior align the
        segment). A prior with two candidate yaws (an ambiguous range match) takes the one
        its points fit, if the other's do not; on an ``aligned`` segment a prior left
        without a yaw is checked at the yaw the segment's pose gives the keyframe."""
        cfg = self.retriever.config.map_scale
        n_keyframes = self._segment_keyframes.get(self._keyframes[kf_id].segment_id, 0)
        if not cfg.enabled or n_keyframes < cfg.min_keyframes:
            return prior
        points = self.vo.keyframe_points(kf_id, cfg.min_observations)
        if points is None:
            return prior
        scale = None
        if prior.yaw_world_rad is not None:
            scale = self.retriever.map_scale(prior, *points)
        elif prior.yaw_candidates:
            prior, scale = self._pick_yaw(kf_id, prior, points)
        if scale is None and aligned and cfg.check_position_priors:
            yaw_rad = self._estimated_yaw(kf_id)
            at_yaw = dataclasses.replace(prior, yaw_world_rad=yaw_rad, yaw_candidates=())
            fit = self.retriever.map_scale(at_yaw, *points)
            if fit is not None and fit.spread_log > cfg.max_spread_log and cfg.drop_unfit:
                logger.debug(
                    "keyframe %d: position prior off the map (%.2f)", kf_id, fit.spread_log
                )
                return None
            return prior
        if scale is None:
            return prior
        logger.debug(
            "keyframe %d: map scale %.3f m/unit, spread %.2f over %d points",
            kf_id,
            scale.metres_per_unit,
            scale.spread_log,
            scale.n_points,
        )
        if scale.spread_log > cfg.max_spread_log:  # the points do not fit: another place
            return (
                None
                if cfg.drop_unfit
                else dataclasses.replace(prior, yaw_world_rad=None, sigma_yaw_rad=None)
            )
        if not aligned:
            self.backend.add_scale(kf_id, scale.metres_per_unit, scale.sigma_log)
        return prior

    def _estimated_yaw(self, kf_id: int) -> float:
        """Map-frame yaw (rad) of keyframe ``kf_id``: the segment's previous keyframe's
        estimated rotation carried on by the VO's rotation since it."""
        R_vo_ref, R_vo_cur = self._ref.T_vo_cam[:3, :3], self._keyframes[kf_id].T_vo_cam[:3, :3]
        return yaw_of_R_world_cam(self._T_world_ref[:3, :3] @ R_vo_ref.T @ R_vo_cur)

    def _pick_yaw(self, kf_id: int, prior: Prior, points) -> tuple[Prior, MapScale | None]:
        """``prior`` with the one of its ``yaw_candidates`` whose ``points`` (bearings,
        depths) fit the map within ``max_spread_log``, and that fit; unchanged and None
        when none or both fit."""
        limit = self.retriever.config.map_scale.max_spread_log
        fitting = []
        for yaw_rad, sigma_rad in prior.yaw_candidates:
            candidate = dataclasses.replace(
                prior, yaw_world_rad=yaw_rad, sigma_yaw_rad=sigma_rad, yaw_candidates=()
            )
            scale = self.retriever.map_scale(candidate, *points)
            if scale is not None and scale.spread_log <= limit:
                fitting.append((candidate, scale))
        if len(fitting) != 1:
            return prior, None
        logger.debug(
            "keyframe %d: of %d yaws only %.1f deg fits",
            kf_id,
            len(prior.yaw_candidates),
            np.degrees(fitting[0][0].yaw_world_rad),
        )
        return fitting[0]

    def _add_to_backend(self, kf: Keyframe) -> None:
        self._note_heights([kf])
        self._segment_keyframes[kf.segment_id] = self._segment_keyframes.get(kf.segment_id, 0) + 1
        path = self._segment_path.setdefault(kf.segment_id, [])
        if len(path) < BRIDGE_FIXES:  # the speed scale concerns a segment's start: bounded
            path.append((kf.t_sec, kf.T_vo_cam[:3, 3].copy()))
        scale = self._metres_per_unit(kf.segment_id)
        if scale is None and self.retriever.config.bridge_speed_scale:
            scale = self._bridged_scale(path)
        if kf.new_segment or kf.T_prev_cur is None:
            self.backend.add_keyframe(
                kf.kf_id, kf.t_sec, kf.segment_id, T_vo_cam=kf.T_vo_cam, metres_per_unit=scale
            )
        else:
            self.backend.add_keyframe(
                kf.kf_id,
                kf.t_sec,
                kf.segment_id,
                T_prev_cur=kf.T_prev_cur,
                cov_prev_cur=kf.cov_prev_cur,
                metres_per_unit=scale,
            )

    def _note_heights(self, keyframes) -> None:
        """Keep each VO segment's latest camera height (VO units; None where the VO says the
        cue does not hold: stairs, slopes, not measured yet)."""
        for kf in sorted(keyframes, key=lambda k: k.kf_id):
            self._height_vo[kf.segment_id] = getattr(kf, "camera_height_vo", None)

    def _metres_per_unit(self, segment_id: int) -> float | None:
        """The VO scale from the camera height: carrying height (m) over the VO's (units)."""
        height_vo = self._height_vo.get(segment_id)
        if self.camera_height_m is None or height_vo is None or not height_vo > 0:
            return None
        return self.camera_height_m / height_vo

    def _bridged_scale(self, path: list[tuple[float, np.ndarray]]) -> float | None:
        """Metres per VO unit of a segment that started within ``bridge_max_sec`` of the last
        online pose, while its camera height is unknown: the speed (m/s) of the last online
        poses over the segment's keyframe speed (VO units/s), the path ``[(t_sec, centre)]``
        so far (None: too short, standing, or no recent pose)."""
        fixes = self._recent_fixes
        if len(fixes) < 2 or path[0][0] - fixes[-1][0] > self.retriever.config.bridge_max_sec:
            return None
        dt_sec, dt_vo_sec = fixes[-1][0] - fixes[0][0], path[-1][0] - path[0][0]
        if dt_sec <= 0 or dt_vo_sec < BRIDGE_MIN_PATH_SEC:
            return None
        speed_mps = float(np.linalg.norm(fixes[-1][1] - fixes[0][1])) / dt_sec  # as _bridge
        speed_vo = _path_length([p for _, p in path]) / dt_vo_sec
        if speed_mps < BRIDGE_MIN_SPEED_MPS or not speed_vo > 0:
            return None
        return speed_mps / speed_vo

    # ------------------------------------------------------------------ retrieval

    def _query(self, kf_id: int, image_rgb: np.ndarray, timing_ms: dict) -> RetrievalInfo | None:
        """Describe the keyframe image and query the map around where the back end predicts
        the keyframe (None: no query made)."""
        t0 = time.perf_counter()
        prediction = self.backend.predicted_position(kf_id)
        if prediction is None:  # a segment not aligned (yet): near the last pose, if recent
            prediction = self._bridge(self.backend.keyframe_time(kf_id))
        if not self.retriever.will_query(prediction):
            timing_ms["retrieval"] = _ms_since(t0)
            return None
        predict_ms = _ms_since(t0)
        t0 = time.perf_counter()
        desc, range_pred = self.retriever.describe(image_rgb)  # descriptor
        timing_ms["descriptor"] = _ms_since(t0)
        t0 = time.perf_counter()
        info = self.retriever.query(desc, range_pred, prediction)
        timing_ms["retrieval"] = predict_ms + _ms_since(t0)
        return info

    def _bridge(self, t_sec: float) -> PositionPrediction | None:
        """Constant-velocity guess of the position at ``t_sec`` from the last online poses,
        its sigma ``bridge_sigma_m`` growing ``bridge_sigma_growth_mps`` per second since the
        last one (None without a pose in the last ``bridge_max_sec``)."""
        cfg = self.retriever.config
        if not self._recent_fixes or t_sec - self._recent_fixes[-1][0] > cfg.bridge_max_sec:
            return None
        (t0, p0), (t1, p1) = self._recent_fixes[0], self._recent_fixes[-1]
        velocity = (p1 - p0) / (t1 - t0) if t1 - t0 > 1e-6 else np.zeros(3)
        dt_sec = max(t_sec - t1, 0.0)
        sigma_m = cfg.bridge_sigma_m + cfg.bridge_sigma_growth_mps * dt_sec
        return PositionPrediction(p1 + velocity * dt_sec, sigma_m**2 * np.eye(3))

    def describe(self, image_rgb: np.ndarray) -> np.ndarray:
        """The model's descriptor ``[D]`` (float32, unit length) of one RGB frame."""
        return self.retriever.describe(image_rgb)[0]


def _path_length(centres: list[np.ndarray]) -> float:
    return float(np.linalg.norm(np.diff(np.stack(centres), axis=0), axis=1).sum())


def _ms_since(t0: float) -> float:
    return 1000.0 * (time.perf_counter() - t0)


def get_localizer(
    config: LocalizeConfig,
    model: DescriptorModel,
    db: MapDatabase,
    width: int,
    height: int,
    retriever: Retriever | None = None,
) -> Localizer:
    """A ``Localizer`` for ``width x height`` equirect frames built from ``config``
    (``retriever``: one of ``db`` and ``model`` to use instead of a plain ``Retriever``)."""
    retriever = retriever or Retriever(db, model.eval(), config.retrieval)
    camera_height_m = config.camera_height_m
    if camera_height_m is None:
        camera_height_m = retriever.map_camera_height_m()
        logger.info("camera height above the ground from the map: %s m", camera_height_m)
    yaw, up_axis_cam = config.retrieval.yaw, config.backend.up_axis_cam
    confirmer = None
    if yaw.confirm_deg is not None and up_axis_cam is not None:
        confirmer = YawConfirmer(yaw.confirm_deg, yaw.confirm_keyframes, up_axis_cam)
    return Localizer(
        get_visual_odometry(config.vo, width, height),
        retriever,
        get_backend(config.backend, metric_scale=False),
        config.retrieval.every_n_keyframes,
        camera_height_m,
        confirmer,
    )
