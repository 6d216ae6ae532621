"""Priors file format, time matching, confidence -> sigma; malformed input names the line."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.backend import PriorSet, match_priors, read_priors, write_priors
from i3dslam.errors import DataError
from i3dslam.geometry import read_tum


def test_round_trip(tmp_path):
    priors = PriorSet([0.0, 1.5, 3.0], np.arange(9.0).reshape(3, 3), [1.0, 2.5, 0.3])
    back = read_priors(write_priors(tmp_path / "p.txt", priors))
    np.testing.assert_allclose(back.t_sec, priors.t_sec)
    np.testing.assert_allclose(back.position_world_m, priors.position_world_m)
    np.testing.assert_allclose(back.sigma_m, priors.sigma_m)


def test_comments_and_commas(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text("# header\n\n0.0 1 2 3 1.0\n  # indented comment\n1.0,4,5,6,2.0\n")
    priors = read_priors(path)
    assert len(priors) == 2 and priors.sigma_m[1] == 2.0


@pytest.mark.parametrize(
    "line, message",
    [
        ("1.0 2 3 4", "expected 5 numbers"),
        ("1.0 2 3 4 1 9", "expected 5 numbers"),
        ("1.0 2 x 4 1", "non-numeric"),
        ("1.0 2 nan 4 1", "non-finite"),
        ("1.0 2 3 inf 1", "non-finite"),
        ("1.0 2 3 4 0", "sigma_m must be positive"),
        ("1.0 2 3 4 -1", "sigma_m must be positive"),
    ],
)
def test_malformed_prior_names_line(tmp_path, line, message):
    path = tmp_path / "p.txt"
    path.write_text(f"# t x y z sigma\n0.0 1 2 3 1\n{line}\n")
    with pytest.raises(DataError, match=rf"p\.txt:3: .*{message}"):
        read_priors(path)


def test_missing_or_empty(tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_priors(tmp_path / "absent.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(DataError, match="no priors"):
        read_priors(tmp_path / "empty.txt")


def test_malformed_odometry_names_line(tmp_path):
    path = tmp_path / "odom.tum"
    path.write_text("0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n0.2 1 0 0 0 0 0.5 0.5\n")
    with pytest.raises(DataError, match=r"odom\.tum:3: quaternion norm"):
        read_tum(path)
    path.write_text("0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"odom\.tum:2: expected 8"):
        read_tum(path)


def test_match_priors_within_tolerance():
    t_odom = np.array([0.0, 1.0, 2.0, 3.0])
    idx = match_priors(t_odom, np.array([-0.01, 0.96, 1.52, 2.03, 3.2]), 0.05)
    np.testing.assert_array_equal(idx, [0, 1, -1, 2, -1])
    np.testing.assert_array_equal(
        match_priors(np.array([5.0]), np.array([5.01, 6.0]), 0.05), [0, -1]
    )


def test_round_trip_with_yaw_and_position_only_rows(tmp_path):
    yaw, sigma_yaw = [0.5, np.nan, -3.1], [0.02, np.nan, 0.1]
    priors = PriorSet(
        [0.0, 1.5, 3.0], np.arange(9.0).reshape(3, 3), [1.0, 2.5, 0.3], yaw, sigma_yaw
    )
    path = write_priors(tmp_path / "p.txt", priors)
    assert all(len(line.split()) == 7 for line in path.read_text().splitlines()[1:])
    back = read_priors(path)
    np.testing.assert_array_equal(back.has_yaw, [True, False, True])
    np.testing.assert_allclose(back.yaw_world_rad[[0, 2]], [0.5, -3.1])
    np.testing.assert_allclose(back.sigma_yaw_rad[[0, 2]], [0.02, 0.1])
    assert back.yaw_of(1) == (None, None) and back.yaw_of(0)[0] == pytest.approx(0.5)
    # a file without any yaw stays in the 5-column format
    plain = read_priors(write_priors(tmp_path / "q.txt", PriorSet([0.0], [[1, 2, 3]], [1.0])))
    assert not plain.has_yaw.any()
    assert len((tmp_path / "q.txt").read_text().splitlines()[1].split()) == 5


@pytest.mark.parametrize(
    "line, message",
    [
        ("1.0 2 3 4 1", "expected 7 numbers"),
        ("1.0 2 3 4 1 0.1 -0.2", "sigma_yaw_rad must be positive"),
    ],
)
def test_malformed_yaw_prior_names_line(tmp_path, line, message):
    path = tmp_path / "p.txt"
    path.write_text(f"0.0 1 2 3 1 0.1 0.02\n{line}\n")
    with pytest.raises(DataError, match=rf"p\.txt:2: .*{message}"):
        read_priors(path)
