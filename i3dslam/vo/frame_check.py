"""Input faults found before tracking: frozen (repeated) frames, black frames, timestamps
that do not increase.

A camera driver that stalls repeats its last buffer; tracked, such frames look like a
camera standing still while the walker moves on. A black frame (lens covered, a dropped
exposure) has no features. Both, and a frame whose timestamp does not increase, are
*skipped*: the VO reports ``TrackingStatus.SKIPPED`` for them (no pose) and keeps its map,
instead of tracking them as motion or dropping the segment. ``FrameCheck.check`` compares
each frame with the previous one (mean absolute grey difference over the whole image:
bit-identical repeats give 0, two frames of a moving camera several grey levels) and logs
one warning when a run of faulty frames starts and one with its count when it ends;
``counts`` totals the skipped frames per fault for the run's metrics.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from pydantic import Field

from ..config import StrictModel

logger = logging.getLogger(__name__)

FAULTS = ("frozen", "black", "timestamp")


class FrameCheckConfig(StrictModel):
    """Thresholds of ``FrameCheck``, in grey levels of 8-bit images."""

    frozen_max_mean_diff: float = Field(
        0.5, ge=0, description="mean |frame - previous frame| below which a frame repeats"
    )
    black_max_mean: float = Field(5.0, ge=0, description="mean grey below which a frame is black")
    black_max_p99: float = Field(20.0, ge=0, description="... and its 99th percentile below this")


def _grey(image: np.ndarray) -> np.ndarray:
    """``[H, W]`` uint8 grey of an ``[H, W, 3]`` RGB or ``[H, W]`` grey frame."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


class FrameCheck:
    """Call ``check(image, t_sec, frame_index)`` once per frame, in order."""

    def __init__(self, config: FrameCheckConfig | None = None) -> None:
        self.config = config or FrameCheckConfig()
        self.counts = dict.fromkeys(FAULTS, 0)
        self._previous: np.ndarray | None = None
        self._t_last_sec = -np.inf
        self._run: tuple[str, int, int] | None = None  # fault, first frame, length

    def check(self, image: np.ndarray, t_sec: float, frame_index: int) -> str | None:
        """Why the frame must be skipped (``"frozen ..."``, ``"black ..."``,
        ``"timestamp ..."``), or None for a frame to track."""
        grey = _grey(image)
        fault, reason = self._fault(grey, t_sec)
        self._previous = grey
        if fault != "timestamp":
            self._t_last_sec = t_sec
        if fault is None:
            self._end_run()
            return None
        self.counts[fault] += 1
        if self._run is not None and self._run[0] == fault:
            self._run = (fault, self._run[1], self._run[2] + 1)
        else:
            self._end_run()
            self._run = (fault, frame_index, 1)
            logger.warning("frame %d: %s; skipping such frames (no pose)", frame_index, reason)
        return reason

    def _fault(self, grey: np.ndarray, t_sec: float) -> tuple[str | None, str]:
        c = self.config
        if t_sec <= self._t_last_sec:
            return "timestamp", f"timestamp {t_sec:.3f} s not after {self._t_last_sec:.3f} s"
        mean = float(grey.mean())
        if mean < c.black_max_mean and np.percentile(grey, 99) < c.black_max_p99:
            return "black", f"black frame (mean grey {mean:.1f})"
        previous = self._previous
        if previous is not None and previous.shape == grey.shape:
            diff = float(cv2.absdiff(grey, previous).mean())
            if diff < c.frozen_max_mean_diff:
                return "frozen", f"frozen frame (mean difference {diff:.2f} to the previous)"
        return None, ""

    def _end_run(self) -> None:
        if self._run is not None:
            fault, first, n = self._run
            logger.warning("frames %d-%d: %d %s frames skipped", first, first + n - 1, n, fault)
        self._run = None

    def summary(self) -> dict[str, int]:
        """Skipped frames per fault so far (``{"frozen": n, "black": n, "timestamp": n}``)."""
        return dict(self.counts)
