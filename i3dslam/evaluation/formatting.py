"""How a metric is printed in a result table: ``fmt(value, spec, unit)``, ``-`` when missing.

Used by the CLI tables (``eval``, ``eval-vo``, ``demo``) and the benchmark scripts, so that
every table shows a missing value (``None`` or NaN) the same way.
"""

from __future__ import annotations

import math

MISSING = "-"


def fmt(value: float | None, spec: str = ".3f", unit: str = "") -> str:
    """``format(value, spec) + unit`` (e.g. ``fmt(0.1234, ".2f", " m") == "0.12 m"``,
    ``fmt(0.5, ".0%") == "50%"``); ``MISSING`` for ``None`` or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return MISSING
    return f"{format(value, spec)}{unit}"
