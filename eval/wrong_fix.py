"""A wrong first fix on demand: a ``Retriever`` whose first answers place the camera elsewhere.

The map's real retrievals only sometimes make a wrong first fix, and then by chance, so how
fast one is undone cannot be measured on purpose from them. ``WrongFirstFix`` answers the
first ``n_wrong`` queries of a run with confident priors of a consistent wrong place: the
keyframes' true poses moved rigidly (a yaw turn about the first one and a shift of
``offset_m``, so that the first lands on a map keyframe that far away), with the position
and yaw sigmas of a confident match. Those priors agree with each other and with the VO, as
the burst of one wrongly recognized place does. Every later query is the real retrieval.
Nothing of the map fit can vet them (no map keyframe is named), so the first fix is made
from them alone: what follows measures only how the run gets out of it.

The true pose of a queried keyframe is found from its image (a hash of the frame's pixels),
so the retriever needs no hook into the localizer beyond ``describe`` and ``query``.
"""

from __future__ import annotations

import hashlib

import numpy as np

from i3dslam.geometry import rotation_about_z, wrap_angle_rad, yaw_of_R_world_cam
from i3dslam.loc.retriever import Prior, RetrievalInfo, Retriever

WRONG_SIGMA_M = 1.0  # position sigma of the injected priors: a confident match
WRONG_SIGMA_YAW_DEG = 2.0  # yaw sigma of the injected priors


def image_key(image_rgb: np.ndarray) -> str:
    """The hash of a frame's pixels: which frame of the sequence it is."""
    return hashlib.sha1(np.ascontiguousarray(image_rgb).tobytes()).hexdigest()


class WrongFirstFix(Retriever):
    """``Retriever`` of ``db`` / ``model`` / ``config`` whose first ``n_wrong`` answers are a
    wrong place ``offset_m`` (at least) from the truth; ``truth_of`` maps ``image_key`` of
    each frame to its true ``T_world_cam`` ``[4, 4]``; ``rng`` draws the place and turn."""

    def __init__(
        self,
        db,
        model,
        config,
        truth_of: dict[str, np.ndarray],
        offset_m: float,
        rng: np.random.Generator,
        n_wrong: int = 3,
    ) -> None:
        super().__init__(db, model, config)
        self.truth_of, self.offset_m, self.rng = truth_of, offset_m, rng
        self.n_wrong, self.n_injected = n_wrong, 0
        self._current: np.ndarray | None = None  # true pose of the frame just described
        self._move: tuple[np.ndarray, np.ndarray] | None = None  # (R [3, 3], t [3]) world

    def describe(self, image_rgb: np.ndarray):
        self._current = self.truth_of.get(image_key(image_rgb))
        return super().describe(image_rgb)

    def query(self, desc, range_pred, prediction) -> RetrievalInfo:
        if self.n_injected >= self.n_wrong or self._current is None:
            return super().query(desc, range_pred, prediction)
        if self._move is None:
            self._move = self._draw_move(self._current)
        R, t = self._move
        position_m = R @ self._current[:3, 3] + t
        yaw_rad = wrap_angle_rad(yaw_of_R_world_cam(R @ self._current[:3, :3]))
        self.n_injected += 1
        prior = Prior(position_m, WRONG_SIGMA_M, yaw_rad, np.radians(WRONG_SIGMA_YAW_DEG))
        return RetrievalInfo("global", None, position_m[None], np.zeros(1), 1.0, prior)

    def _draw_move(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A yaw turn and shift taking the first queried keyframe's true position onto a map
        keyframe at least ``offset_m`` away (the nearest such one in a random direction)."""
        keys_m = self.db.T_world_key[:, :3, 3]
        p_m = T_world_cam[:3, 3]
        far = np.flatnonzero(np.linalg.norm(keys_m[:, :2] - p_m[:2], axis=1) >= self.offset_m)
        if not len(far):
            raise ValueError(f"no map keyframe is {self.offset_m:g} m from the first keyframe")
        direction = self.rng.normal(size=2)
        target = p_m[:2] + self.offset_m * direction / np.linalg.norm(direction)
        key = far[np.argmin(np.linalg.norm(keys_m[far, :2] - target, axis=1))]
        R = rotation_about_z(self.rng.uniform(-np.pi, np.pi))
        return R, keys_m[key] - R @ p_m
