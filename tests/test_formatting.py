"""fmt: one way to print a metric (or its absence) in every result table."""

import math

from i3dslam.evaluation.formatting import MISSING, fmt


def test_fmt_applies_the_spec_and_unit_and_marks_missing_values():
    assert fmt(0.12345) == "0.123"
    assert fmt(0.12345, ".2f", " m") == "0.12 m"
    assert fmt(0.456, ".0%") == "46%"
    assert fmt(3.25, ".1f", "x") == "3.2x"
    assert fmt(7, "d") == "7"
    assert fmt(None, ".2f", " m") == MISSING == "-"
    assert fmt(math.nan) == MISSING
