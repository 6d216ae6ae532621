"""Yaw confirmation before a segment is aligned: the VO's turn carries a yaw from one
keyframe to the next; a yaw that disagrees with every recent one is dropped, the position
stays, and an aligned segment's yaws all go on."""

from __future__ import annotations

import numpy as np
from oracle import OracleModel
from scipy.spatial.transform import Rotation

from i3dslam.geometry import wrap_angle_rad, yaw_of_R_world_cam
from i3dslam.loc.config import LocalizeConfig
from i3dslam.loc.localizer import get_localizer
from i3dslam.loc.retriever import Prior
from i3dslam.loc.yaw_confirm import YawConfirmer

UP_CAM = (0.0, -1.0, 0.0)  # COLMAP camera: y down
R_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # cam -> world, yaw 0


def R_vo_cam(turn_deg: float, tilt_deg: float = 0.0) -> np.ndarray:
    """A camera turned ``turn_deg`` about world +z (the VO frame is the world turned and
    tilted by a fixed rotation), slightly pitched by ``tilt_deg``."""
    R_world_cam = Rotation.from_euler("z", turn_deg, degrees=True).as_matrix() @ R_LEVEL
    R_world_cam = R_world_cam @ Rotation.from_euler("x", tilt_deg, degrees=True).as_matrix()
    R_vo_world = Rotation.from_euler("xyz", [20.0, -35.0, 70.0], degrees=True).as_matrix()
    return R_vo_world @ R_world_cam


def test_carried_yaw_follows_the_vo_turn():
    confirmer = YawConfirmer(5.0, 3, UP_CAM)
    for a_deg, b_deg in ((10.0, 47.0), (170.0, -160.0), (0.0, -90.0)):
        carried = confirmer.carried(R_vo_cam(a_deg), np.radians(a_deg + 30.0), R_vo_cam(b_deg))
        assert abs(np.degrees(wrap_angle_rad(carried - np.radians(b_deg + 30.0)))) < 1e-6
    # a pitch of a few degrees changes the carried turn by far less than a degree
    carried = confirmer.carried(R_vo_cam(0.0, 3.0), 0.0, R_vo_cam(40.0, -2.0))
    assert abs(np.degrees(carried) - 40.0) < 0.5
    assert yaw_of_R_world_cam(R_LEVEL) == 0.0


def test_unconfirmed_yaw_is_dropped_and_a_consistent_one_goes_on():
    confirmer = YawConfirmer(5.0, 2, UP_CAM)
    p = np.zeros(3)

    def check(turn_deg, yaw_deg, aligned=False, segment=0):
        prior = Prior(p, 3.0, np.radians(yaw_deg), np.radians(4.0))
        return confirmer.check(segment, R_vo_cam(turn_deg), prior, aligned)

    first = check(0.0, 100.0)
    assert first.yaw_world_rad is None and first.sigma_m == 3.0  # nothing to agree with yet
    assert check(20.0, 55.0).yaw_world_rad is None  # 100 + 20 expected: off by 65
    confirmed = check(30.0, 128.0)  # 100 + 30 = 130 from the first: within 5
    assert abs(np.degrees(confirmed.yaw_world_rad) - 128.0) < 1e-9
    assert check(0.0, 10.0, segment=1).yaw_world_rad is None  # another segment: its own
    assert check(60.0, 158.0).yaw_world_rad is not None  # 128 + 30 from the last
    assert check(0.0, -170.0, aligned=True).yaw_world_rad is not None  # aligned: no vetting
    # only the last confirm_keyframes yaws count: with 1, the one before it is forgotten
    forgetful = YawConfirmer(5.0, 1, UP_CAM)
    for turn_deg, yaw_deg in ((0.0, 100.0), (20.0, 55.0), (30.0, 130.0)):
        prior = Prior(p, 3.0, np.radians(yaw_deg), np.radians(4.0))
        assert forgetful.check(0, R_vo_cam(turn_deg), prior, False).yaw_world_rad is None
    no_yaw = Prior(p, 3.0)
    assert confirmer.check(0, R_vo_cam(0.0), no_yaw, False) is no_yaw


def test_localize_config_switches_the_confirmation(campus, oracle_db):
    db, keys = oracle_db
    model = OracleModel(campus.sequences["train_00_sunny_noon"], keys)
    assert get_localizer(LocalizeConfig(), model, db, 256, 128).yaw_confirmer is None
    config = LocalizeConfig.model_validate({"retrieval": {"yaw": {"confirm_deg": 7.0}}})
    confirmer = get_localizer(config, model, db, 256, 128).yaw_confirmer
    assert confirmer.confirm_rad == np.radians(7.0) and confirmer.confirm_keyframes == 3
