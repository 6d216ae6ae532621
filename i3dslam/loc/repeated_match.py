"""Yaws from the same map keyframe, one query after another, count as one measurement.

While the camera passes a map keyframe, successive keyframes retrieve it again and again.
Their yaws come from the same range image and share its error (the bias of the predicted
range image against it). Taken as independent, n of them pull the heading n times as hard
towards that one error: on the demo's winter traversal five priors in a row of one map
keyframe, each 7-10 degrees off, turned the online heading 6 degrees for ten seconds.
``RepeatedMatches.discount`` gives the n-th prior in a row of a VO segment from the same map
keyframe its yaw sigma x sqrt(n) (``retrieval.repeated_match: yaw``), so that the run of
them weighs about as much as one; ``discount_position`` (``yaw_and_position``) widens the
position sigma too (the positions are the keyframe's, but the camera moves past it, so their
errors change: it cost online APE, docs/experiments.md 2026-12-17).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .retriever import Prior


class RepeatedMatches:
    """Counts each segment's run of priors from one map keyframe (``Prior.key_index``) and
    widens their yaw sigma, and their position sigma too with ``discount_position``."""

    def __init__(self, discount_position: bool = False) -> None:
        self.discount_position = discount_position
        self._segment_id: int | None = None
        self._key_index: int | None = None
        self._count = 0

    def discount(self, segment_id: int, prior: Prior) -> Prior:
        """``prior`` with ``sigma_yaw_rad`` (and ``sigma_m``) x sqrt(n) when it is the n-th in
        a row of ``segment_id`` from its map keyframe (unchanged for the first, or without a
        ``key_index``)."""
        same = (
            segment_id == self._segment_id
            and prior.key_index is not None
            and prior.key_index == self._key_index
        )
        self._count = self._count + 1 if same else 1
        self._segment_id, self._key_index = segment_id, prior.key_index
        if self._count == 1:
            return prior
        factor = float(np.sqrt(self._count))
        sigma_yaw = None if prior.sigma_yaw_rad is None else prior.sigma_yaw_rad * factor
        sigma_m = prior.sigma_m * factor if self.discount_position else prior.sigma_m
        return dataclasses.replace(prior, sigma_m=sigma_m, sigma_yaw_rad=sigma_yaw)
