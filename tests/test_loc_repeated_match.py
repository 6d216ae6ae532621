"""Repeated matches of one map keyframe: the n-th in a row weighs 1/n."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.loc.repeated_match import RepeatedMatches
from i3dslam.loc.retriever import Prior


def _prior(key: int | None, yaw: bool = True) -> Prior:
    return Prior(np.zeros(3), 3.0, 0.5 if yaw else None, 0.1 if yaw else None, key)


def test_the_nth_prior_in_a_row_of_one_keyframe_gets_sqrt_n_sigmas():
    repeats = RepeatedMatches(discount_position=True)
    sigmas = [repeats.discount(0, _prior(7)).sigma_m for _ in range(4)]
    assert sigmas == pytest.approx(3.0 * np.sqrt([1, 2, 3, 4]))
    yaw = repeats.discount(0, _prior(7))  # the fifth
    assert yaw.sigma_yaw_rad == pytest.approx(0.1 * np.sqrt(5))
    assert yaw.yaw_world_rad == 0.5 and yaw.key_index == 7


def test_another_keyframe_or_segment_starts_a_new_run():
    repeats = RepeatedMatches(discount_position=True)
    repeats.discount(0, _prior(7))
    assert repeats.discount(0, _prior(8)).sigma_m == 3.0  # another keyframe
    assert repeats.discount(1, _prior(8)).sigma_m == 3.0  # another segment
    assert repeats.discount(1, _prior(8, yaw=False)).sigma_m == pytest.approx(3.0 * np.sqrt(2))
    assert repeats.discount(1, _prior(8, yaw=False)).sigma_yaw_rad is None
    assert repeats.discount(1, _prior(None)).sigma_m == 3.0  # no keyframe known: no run
    assert repeats.discount(1, _prior(None)).sigma_m == 3.0


def test_yaw_only_leaves_the_position_sigma():
    repeats = RepeatedMatches()  # the default: the yaw only
    repeats.discount(0, _prior(7))
    second = repeats.discount(0, _prior(7))
    assert second.sigma_m == 3.0 and second.sigma_yaw_rad == pytest.approx(0.1 * np.sqrt(2))
