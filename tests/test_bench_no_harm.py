"""``eval/bench_no_harm.py``: the VO-only baselines it compares with and its verdict."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import VO_SCALE, as_vo_segment, drifting_vo, route

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "eval"))
from bench_faults import vo_ape_first_m  # noqa: E402
from bench_no_harm import table, verdict  # noqa: E402


def test_vo_baseline_of_an_exact_copy_is_zero():
    gt = route(120)
    vo = as_vo_segment(gt, 0, len(gt), VO_SCALE)  # gt in its first camera's frame, scaled
    assert vo_ape_first_m(gt, vo) == pytest.approx(0.0, abs=1e-6)
    assert vo_ape_first_m(gt, vo, first_m=None) == pytest.approx(0.0, abs=1e-6)


def test_vo_baseline_without_hindsight_is_worse_than_the_whole_fit():
    """A VO whose yaw drifts: fitted over its first 30 m, the error grows with the route;
    fitted to the whole truth (hindsight), it spreads and is smaller."""
    gt = route(300)
    vo = drifting_vo(gt, yaw_drift_rad=0.004)
    first_m, whole_m = vo_ape_first_m(gt, vo), vo_ape_first_m(gt, vo, first_m=None)
    assert whole_m < first_m and first_m > 10.0
    assert vo_ape_first_m(gt, vo, first_m=1e6) == pytest.approx(whole_m)


def test_verdict_and_table():
    row = {"dataset": "data/ls", "sequence": "eval_00_fog", "message": ""}
    assert verdict(row) == "-"
    row.update(fused_ape_m=2.0, fused_mean_m=1.8, vo_first30m_m=40.0)
    assert verdict(row) == "no harm met; mean <= 3 m and <= VO/10 met"
    row.update(fused_ape_m=50.0, fused_mean_m=45.0)
    assert verdict(row).startswith("no harm MISSED")
    failed = {"dataset": "d", "sequence": "s", "message": "localize exit 1: a | b"}
    lines = table([row, failed]).splitlines()
    assert len(lines) == 4 and "a / b" in lines[3] and "50.00 / 45.00" in lines[2]
    assert np.all([line.count("|") == lines[0].count("|") for line in lines])
