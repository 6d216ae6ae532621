"""Online localization on the tiny simulated campus: the full loop with an oracle place
recognizer (proves VO + retrieval + iSAM2 localize in the map frame), the run folder's files,
and that frames are never given a pose they did not earn."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from oracle import OracleModel, input_key, place_code

from i3dslam.backend import read_priors
from i3dslam.config import load_config
from i3dslam.dataset import Dataset, Sequence
from i3dslam.errors import DataError
from i3dslam.evaluation.trajectory_metrics import ape
from i3dslam.geometry import read_tum, wrap_angle_rad, yaw_of_R_world_cam
from i3dslam.loc.config import LocalizeConfig
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.inputs import image_input, range_input
from i3dslam.loc.localize_run import localize
from i3dslam.loc.localizer import STAGES, get_localizer
from i3dslam.loc.map_keyframes import map_keyframe_poses
from i3dslam.pipelines.localize_eval import evaluate_and_plot
from i3dslam.projection import MapProjector

# The tiny route is ~10 m: align a segment after 4 priors (the default 6 would take half of it)
# whatever their spread (pinning the scale to the default 10 % would take most of it).
SMALL_ROUTE = {
    "backend": {
        "min_priors_for_alignment": 4,
        "min_inliers_for_alignment": 3,
        "max_alignment_rel_std": 10.0,
    }
}


@pytest.fixture(scope="module")
def oracle_run(campus, oracle_db, tmp_path_factory):
    db, keys = oracle_db
    seq = campus.sequences["train_00_sunny_noon"]
    steps, errors = [], []
    config = LocalizeConfig.model_validate(SMALL_ROUTE)

    def on_frame(step, error_m):
        steps.append(step)
        errors.append(error_m)

    out_dir = tmp_path_factory.mktemp("oracle")
    out = localize(
        seq, db, OracleModel(seq, keys), config, out_dir, gt=seq.poses_gt, on_frame=on_frame
    )
    scores = evaluate_and_plot(out, seq.poses_gt, seq.name)
    return seq, out, steps, errors, scores


def test_oracle_loop_localizes_in_the_map_frame(oracle_run):
    seq, out, steps, errors, scores = oracle_run
    metrics = json.loads((out / "metrics.json").read_text())
    fused_ape = scores["fused"]["ape"]
    assert fused_ape["alignment"] == "none"
    # No alignment at all, yet as good as VO with a free Sim(3) fit to the ground truth.
    assert fused_ape["rmse_m"] < 1.0
    assert fused_ape["rmse_m"] < 2.0 * scores["vo"]["ape_rmse_m"] + 0.3
    assert metrics["localized_fraction"] >= 0.5
    assert "eval" not in metrics  # scoring is not the localizer's
    # The running error reported per frame is the online pose's error.
    online_ape = scores["fused_online"]["ape"]
    assert np.sqrt(np.mean([e**2 for e in errors if e is not None])) == pytest.approx(
        online_ape["rmse_m"], rel=1e-3
    )
    # Smoothing after the last update re-anchors frames at final keyframe estimates: it
    # covers every online pose and the frames before the alignment, about as accurately.
    assert scores["fused"]["n_poses"] > online_ape["n_poses"]
    assert fused_ape["rmse_m"] <= 1.5 * online_ape["rmse_m"]


def test_no_pose_before_the_segment_is_aligned(oracle_run):
    _, out, steps, _, _ = oracle_run
    first = next(i for i, s in enumerate(steps) if s.localized)
    retrievals = [s.retrieval for s in steps if s.retrieval is not None]
    # Alignment needs 4 priors: the keyframes before it and their frames have no pose.
    assert sum(s.retrieval is not None for s in steps[: first + 1]) >= 4
    assert all(s.T_world_cam is None for s in steps[:first])
    assert all(s.localized == (s.vo_status.value == "tracking") for s in steps[first:])
    assert len(read_tum(out / "fused_online.tum")) == sum(s.localized for s in steps)
    assert sum(s.localized for s in steps) <= len(read_tum(out / "fused.tum")) <= len(steps)
    # search: global (the default): the whole map before the alignment and after it
    assert all(r.mode == "global" and r.radius_m is None for r in retrievals)


def test_run_folder_files_parse(oracle_run):
    seq, out, steps, _, scores = oracle_run
    for name in (
        "fused.tum",
        "fused_online.tum",
        "fused_keyframes.tum",
        "vo.tum",
        "priors.txt",
        "timing.json",
        "metrics.json",
        "eval.json",
        "localize_config.yaml",
        "trajectory_top.png",
        "ape_colormap.png",
    ):
        assert (out / name).is_file(), name
    timing = json.loads((out / "timing.json").read_text())
    assert set(timing["per_stage_ms"]) == set(STAGES)
    assert timing["n_frames"] == len(timing["frames"]) == len(seq)
    assert timing["realtime_factor"] > 0 and timing["rate_hz"] == seq.meta.camera.rate_hz
    priors = read_priors(out / "priors.txt")
    assert len(priors) == sum(
        s.retrieval is not None and s.retrieval.prior is not None for s in steps
    )
    config = load_config(out / "localize_config.yaml", LocalizeConfig)
    assert config.vo.reference_width == seq.meta.camera.width  # resolved for the frames
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0 < metrics["peak_rss_mb"] < 100_000
    fused = read_tum(out / "fused.tum")
    assert scores["fused"]["ape"]["rmse_m"] == pytest.approx(
        ape(seq.poses_gt, fused, "none").rmse_m
    )


def test_untrackable_sequence_gets_no_pose(campus, oracle_db, tmp_path):
    db, keys = oracle_db
    seq = campus.sequences["eval_00_night"]  # too dark for the tiny VO: never initializes
    steps = []
    model, config = OracleModel(seq, keys), LocalizeConfig()
    out = localize(
        seq,
        db,
        model,
        config,
        tmp_path / "night",
        gt=seq.poses_gt,
        on_frame=lambda s, _: steps.append(s),
        max_frames=15,
    )
    assert len(steps) == 15 and not any(s.localized for s in steps)
    assert (out / "fused.tum").read_text() == ""
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["localized_fraction"] == 0.0
    scores = evaluate_and_plot(out, seq.poses_gt, seq.name)
    assert scores["fused"]["ape"] is None and scores["fused"]["note"]


def test_database_of_another_model_is_refused(campus, oracle_db):
    db, keys = oracle_db
    seq = campus.sequences["train_00_sunny_noon"]
    other = MapDatabase(np.eye(3, dtype=np.float32), np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(DataError, match="another model"):
        get_localizer(LocalizeConfig(), OracleModel(seq, keys), other, 256, 128)


def test_vo_keyframes_cross_to_the_localizer_as_values(campus, oracle_db):
    db, keys = oracle_db
    seq = campus.sequences["train_00_sunny_noon"]
    loc = get_localizer(
        LocalizeConfig.model_validate(SMALL_ROUTE),
        OracleModel(seq, keys),
        db,
        seq.meta.camera.width,
        seq.meta.camera.height,
    )
    steps = [loc.step(seq.load_image(i), float(seq.poses_gt.t_sec[i])) for i in range(len(seq))]
    new = [k for s in steps for k in s.vo.new_keyframes]
    assert [k.kf_id for k in new] == list(range(len(new))) and len(new) >= 5  # each once
    assert any(s.vo.updated_keyframes for s in steps)  # bundle adjustment refined some
    with pytest.raises(ValueError, match="read-only"):
        new[0].T_vo_cam[0, 3] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        new[0].T_vo_cam = np.eye(4)
    latest = {}
    for s in steps:
        latest.update((k.kf_id, k) for k in (*s.vo.updated_keyframes, *s.vo.new_keyframes))
    out = loc.trajectories()
    assert all(k is latest[k.kf_id] for k in out.vo_keyframes)  # the last reported values
    assert len(out.online) == sum(s.localized for s in steps) <= len(out.smoothed)
    summary = loc.summary()
    assert summary["n_keyframes"] == len(new) and summary["n_frames"] == len(steps)
    assert summary["backend"]["n_priors_accepted"] > 0
    localized = [k.kf_id for k in new if loc.backend.is_localized(k.kf_id)]
    scale = loc.backend.metres_per_unit(localized[-1])
    assert scale == pytest.approx(summary["scale_per_segment"][0], rel=0.5)
    assert new[0].kf_id not in localized  # before the alignment: no scale either
    assert loc.backend.metres_per_unit(new[0].kf_id) is None


class RangeOracleModel(OracleModel):
    """The oracle that also predicts each frame's range image: the map's projection at its
    true pose (a perfect cross-domain transfer), so priors get a yaw from the range match."""

    has_transfer = True

    def __init__(self, sequence, keys_xyz: np.ndarray, projector):
        super().__init__(sequence, keys_xyz)
        self.range_of = {
            input_key(image_input(sequence.load_image(i))): range_input(
                projector.project(sequence.poses_gt.T_world_cam[i], 30.0, 64, 64), 30.0
            )
            for i in range(len(sequence))
        }

    def describe_images_and_ranges(self, x: torch.Tensor):
        ranges = [self.range_of[input_key(xi.numpy())] for xi in x]
        return self.describe_images(x), torch.from_numpy(np.stack(ranges))


@dataclasses.dataclass
class BlackedOutSequence(Sequence):
    """A sequence whose frames ``black[0] <= i < black[1]`` are black (a blackout)."""

    black: tuple[int, int] = (0, 0)

    def load_image(self, index: int) -> np.ndarray:
        image = super().load_image(index)
        return np.zeros_like(image) if self.black[0] <= index < self.black[1] else image


# the tiny world's sparse LiDAR map (2 m scan spacing, 0.2 m voxels) and its few young VO
# points fit more loosely than the default 0.15 lets through (0.27-0.60 at the right places)
TINY_MAP_FIT = {"max_spread_log": 0.45}


def _range_oracle(tiny_campus):
    """The tiny campus's first train traversal, a map database with range images, and the
    oracle that also predicts each frame's range image."""
    dataset = Dataset.open(tiny_campus)
    seq = dataset.sequences["train_00_sunny_noon"]
    T_world_key = map_keyframe_poses(dataset.lidar_poses, 1.0)
    keys = T_world_key[:, :3, 3]
    projector = MapProjector(dataset.map_points())
    range_db = np.stack(
        [range_input(projector.project(T, 30.0, 64, 64), 30.0)[0] for T in T_world_key]
    )
    codes = np.stack([place_code(k, keys) for k in keys])
    db = MapDatabase(codes, T_world_key, {"max_range_m": 30.0}, range_db)
    return seq, db, RangeOracleModel(seq, keys, projector)


def _ranges_from_elsewhere(db: MapDatabase) -> MapDatabase:
    """``db`` with each keyframe's range image taken from the keyframe half the route away."""
    elsewhere = np.roll(db.range_db, len(db.range_db) // 2, axis=0)
    return MapDatabase(db.desc_db, db.T_world_key, db.meta, elsewhere)


def _step_through(seq, config, model, db):
    """Every frame of ``seq`` through a fresh localizer: the step results."""
    image = seq.load_image(0)
    loc = get_localizer(config, model, db, image.shape[1], image.shape[0])
    return [loc.step(seq.load_image(i), float(seq.t_sec[i])) for i in range(len(seq))]


def test_a_blackout_re_fixes_with_4dof_priors(tiny_campus, tmp_path):
    """Black frames in mid-traversal: never a pose for them, a new VO segment after them that
    is localized again; priors carry the camera's yaw from the range match."""
    seq, db, model = _range_oracle(tiny_campus)
    fields = {f.name: getattr(seq, f.name) for f in dataclasses.fields(Sequence)}
    blacked = BlackedOutSequence(**fields, black=(12, 24))
    config = LocalizeConfig.model_validate(
        {**SMALL_ROUTE, "camera_height_m": 1.6, "retrieval": {"map_scale": TINY_MAP_FIT}}
    )
    steps = []
    out = localize(
        blacked,
        db,
        model,
        config,
        tmp_path / "run",
        gt=seq.poses_gt,
        on_frame=lambda s, _: steps.append(s),
    )
    assert not any(s.localized for s in steps[12:24])
    metrics = json.loads((out / "metrics.json").read_text())
    fix = metrics["fix"]
    assert len(fix["segments"]) >= 2 and fix["time_to_first_fix_sec"] is not None
    assert fix["time_to_refix_sec"][-1] is not None  # localized again after the blackout
    assert any(s.localized for s in steps[24:])
    priors = read_priors(out / "priors.txt")
    # most priors carry a yaw (a young segment's VO points that do not fit the map take it)
    assert priors.has_yaw.sum() > len(priors.t_sec) / 2
    t_index = np.searchsorted(seq.t_sec, priors.t_sec[priors.has_yaw])
    yaw_gt = [yaw_of_R_world_cam(seq.poses_gt.T_world_cam[i, :3, :3]) for i in t_index]
    yaw_world_rad = priors.yaw_world_rad[priors.has_yaw]
    yaw_error_deg = np.degrees(np.abs(wrap_angle_rad(yaw_world_rad - yaw_gt)))
    assert np.median(yaw_error_deg) < 3.0
    assert metrics["online_heading_error"]["median_deg"] < 5.0


def test_after_a_loss_the_search_is_near_a_constant_velocity_guess(campus, oracle_db):
    """The last online poses (1 m/s along x) predict where a new segment's first keyframe
    is searched, with a sigma growing with the time since; too long ago: global."""
    db, keys = oracle_db
    seq = campus.sequences["train_00_sunny_noon"]
    loc = get_localizer(LocalizeConfig(), OracleModel(seq, keys), db, 256, 128)
    for t in np.arange(0.0, 2.01, 0.5):  # as step() records localized frames
        loc._recent_fixes.append((t, np.array([t, 0.0, 1.6])))
    cfg = loc.retriever.config
    guess = loc._bridge(5.0)
    np.testing.assert_allclose(guess.position_world_m, [5.0, 0.0, 1.6], atol=1e-9)
    sigma_m = cfg.bridge_sigma_m + 3.0 * cfg.bridge_sigma_growth_mps
    np.testing.assert_allclose(guess.cov_world_m2, sigma_m**2 * np.eye(3))
    assert loc._bridge(2.0 + cfg.bridge_max_sec + 0.1) is None


def test_after_a_loss_the_speed_before_it_scales_the_new_segment(campus, oracle_db):
    """A new segment whose camera height is not known yet takes its metres per VO unit from
    the speed of the last online poses (1 m/s) over its own (0.5 units/s): 2 m/unit; none
    while its path is short, when the camera stood, or when the last pose is too old."""
    db, keys = oracle_db
    seq = campus.sequences["train_00_sunny_noon"]
    loc = get_localizer(LocalizeConfig(), OracleModel(seq, keys), db, 256, 128)
    for t in np.arange(0.0, 2.01, 0.5):
        loc._recent_fixes.append((t, np.array([t, 0.0, 1.6])))
    path = [(t, np.array([0.0, 0.0, 0.5 * (t - 12.0)])) for t in np.arange(12.0, 14.01, 0.5)]
    assert loc._bridged_scale(path[:1]) is None  # no VO path yet
    assert loc._bridged_scale(path) == pytest.approx(2.0)
    cfg = loc.retriever.config
    late = [(t + cfg.bridge_max_sec, p) for t, p in path]
    assert loc._bridged_scale(late) is None
    loc._recent_fixes = [(t, np.array([0.0, 0.0, 1.6])) for t in np.arange(0.0, 2.01, 0.5)]
    assert loc._bridged_scale(path) is None  # standing: no speed to carry over


def test_without_the_camera_height_the_map_ranges_give_the_scale(tiny_campus):
    """The VO's camera-height cue off: with the map's ranges against the VO's points the
    first priors with a yaw align the segment, in metres; without them the segment waits
    for priors spread enough to fix the scale."""
    seq, db, model = _range_oracle(tiny_campus)
    first_fix, error_m = {}, {}
    for map_scale in (True, False):
        config = LocalizeConfig.model_validate(
            {
                **SMALL_ROUTE,
                "vo": {"refine": {"ground_height_sigma": None}},
                "retrieval": {"map_scale": {**TINY_MAP_FIT, "enabled": map_scale}},
            }
        )
        steps = _step_through(seq, config, model, db)
        localized = [s for s in steps if s.localized]
        first_fix[map_scale] = localized[0].frame_index
        error_m[map_scale] = np.median(
            [
                np.linalg.norm(s.T_world_cam[:3, 3] - seq.poses_gt.positions_xyz[s.frame_index])
                for s in localized
            ]
        )
    assert first_fix[True] < first_fix[False]
    assert error_m[True] < 1.0


def test_priors_whose_range_image_the_vo_points_do_not_fit_are_dropped(tiny_campus):
    """A database whose range images were rendered elsewhere on the route (its positions and
    codes right), every yaw let through however ambiguous: the VO's points do not fit the
    matched keyframe's ranges, so those priors are dropped; with the map's scale off they
    all reach the back end."""
    seq, db, model = _range_oracle(tiny_campus)
    moved = _ranges_from_elsewhere(db)
    n_priors = {}
    for map_scale in (True, False):
        config = LocalizeConfig.model_validate(
            {
                **SMALL_ROUTE,
                "retrieval": {
                    "map_scale": {"enabled": map_scale},  # the default limit
                    "yaw": {"min_peak_gap": 0.0, "sigma_max_deg": 180.0},
                },
            }
        )
        steps = _step_through(seq, config, model, moved)
        n_priors[map_scale] = sum(
            s.retrieval is not None and s.retrieval.prior is not None for s in steps
        )
    assert n_priors[False] >= 10
    assert n_priors[True] <= n_priors[False] // 2, n_priors  # the young segment's pass


def test_an_ambiguous_yaw_is_decided_by_the_vo_points(tiny_campus):
    """Every range match taken as ambiguous (any peak gap is below 2): no prior keeps a yaw
    of its own, but with ``resolve_ambiguous`` the yaw whose VO points fit the map keyframe's
    ranges goes on, and it is the camera's; without it no prior has a yaw. (At the tiny
    world's usual limit, 0.45, both yaws of most matches fit; at 0.25 the wrong ones do not.)"""
    seq, db, model = _range_oracle(tiny_campus)
    yaw_errors_deg = {}
    for resolve in (True, False):
        config = LocalizeConfig.model_validate(
            {
                **SMALL_ROUTE,
                "retrieval": {
                    "map_scale": {"max_spread_log": 0.25},
                    "yaw": {"min_peak_gap": 2.0, "resolve_ambiguous": resolve},
                },
            }
        )
        steps = _step_through(seq, config, model, db)
        priors = [
            (s.frame_index, s.retrieval.prior)
            for s in steps
            if s.retrieval is not None and s.retrieval.prior is not None
        ]
        yaw_errors_deg[resolve] = [
            abs(
                np.degrees(
                    wrap_angle_rad(
                        p.yaw_world_rad - yaw_of_R_world_cam(seq.poses_gt.T_world_cam[i][:3, :3])
                    )
                )
            )
            for i, p in priors
            if p.yaw_world_rad is not None
        ]
    assert not yaw_errors_deg[False]
    assert len(yaw_errors_deg[True]) >= 3
    assert np.median(yaw_errors_deg[True]) <= 5.0, yaw_errors_deg[True]


def test_position_priors_of_an_aligned_segment_are_checked_at_its_yaw(tiny_campus):
    """Priors without a yaw (yaws off) from a database whose range images were rendered
    elsewhere: once the segment is aligned, each is checked at the keyframe's estimated yaw
    and dropped; unchecked, they all reach the back end."""
    seq, db, model = _range_oracle(tiny_campus)
    moved = _ranges_from_elsewhere(db)
    n_priors = {}
    for check in (True, False):
        config = LocalizeConfig.model_validate(
            {
                **SMALL_ROUTE,
                "camera_height_m": 1.6,
                "retrieval": {
                    "map_scale": {"check_position_priors": check},  # the default limit
                    "yaw": {"enabled": False},
                },
            }
        )
        steps = _step_through(seq, config, model, moved)
        first = next(i for i, s in enumerate(steps) if s.localized)
        n_priors[check] = sum(
            s.retrieval is not None and s.retrieval.prior is not None for s in steps[first + 1 :]
        )
    assert n_priors[False] >= 5
    assert n_priors[True] <= n_priors[False] // 2, n_priors
