"""The VO's map of one segment: keyframes with their keypoints and triangulated points.

Points live in growable arrays (positions in the VO frame, a representative descriptor,
visibility statistics); each keyframe keeps, per keypoint, the id of the point it observes
(-1 for none). That is all the tracker and the window bundle adjustment need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .features import Features

_DETACH_REACH = 48  # >= window + covisible keyframes of the default refinement


@dataclass
class MapKeyframe:
    """A keyframe inside the map: ``T_cam_vo`` ``[4, 4]``, its features and, per keypoint,
    the observed point id ``point_ids`` ``[N]`` (-1 for none)."""

    kf_id: int
    frame_index: int
    t_sec: float
    T_cam_vo: np.ndarray
    features: Features
    point_ids: np.ndarray


class LocalMap:
    """Keyframes and map points of one VO segment."""

    def __init__(self, capacity: int = 4096) -> None:
        self.keyframes: list[MapKeyframe] = []
        self.positions_vo = np.zeros((capacity, 3))
        self.descriptors = np.zeros((capacity, 32), np.uint8)
        self.n_visible = np.zeros(capacity, np.int32)  # predicted inside a tracked frame
        self.n_found = np.zeros(capacity, np.int32)  # ... and matched there
        self.n_obs = np.zeros(capacity, np.int32)  # keyframes observing it
        self.alive = np.zeros(capacity, bool)
        self.n_points = 0
        self.ground_height: float | None = None  # camera above the ground, VO units

    # ------------------------------------------------------------------ points

    def add_points(
        self, positions_vo: np.ndarray, descriptors: np.ndarray, n_obs: int = 2
    ) -> np.ndarray:
        """Append points ``[N, 3]`` with descriptors ``[N, 32]``, each seen by ``n_obs``
        keyframes; returns their ids ``[N]``."""
        n = len(positions_vo)
        while self.n_points + n > len(self.alive):
            self._grow()
        ids = np.arange(self.n_points, self.n_points + n)
        self.positions_vo[ids] = positions_vo
        self.descriptors[ids] = descriptors
        self.n_visible[ids] = 1
        self.n_found[ids] = 1
        self.n_obs[ids] = n_obs
        self.alive[ids] = True
        self.n_points += n
        return ids

    def _grow(self) -> None:
        cap = 2 * len(self.alive)
        for name in ("positions_vo", "descriptors", "n_visible", "n_found", "n_obs", "alive"):
            old = getattr(self, name)
            new = np.zeros((cap, *old.shape[1:]), old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    def remove_points(self, ids: np.ndarray) -> None:
        """Mark points dead and detach them from the keyframes that may still see them (the
        bundle-adjustment reach; older ones only ever read live points)."""
        if len(ids) == 0:
            return
        self.alive[ids] = False
        dead = ~self.alive[: self.n_points]
        for kf in self.keyframes[-_DETACH_REACH:]:
            attached = kf.point_ids >= 0
            kf.point_ids[attached & dead[np.maximum(kf.point_ids, 0)]] = -1

    def cull(self, min_found_ratio: float, protect_ids: np.ndarray) -> int:
        """Drop points found in fewer than ``min_found_ratio`` of the frames predicting them
        (after being predicted at least 4 times); ``protect_ids`` are kept regardless."""
        n = self.n_points
        ratio = self.n_found[:n] / np.maximum(self.n_visible[:n], 1)
        bad = self.alive[:n] & (self.n_visible[:n] >= 4) & (ratio < min_found_ratio)
        bad[protect_ids] = False
        ids = np.flatnonzero(bad)
        self.remove_points(ids)
        return len(ids)

    # ------------------------------------------------------------------ keyframes

    def add_keyframe(self, kf: MapKeyframe) -> None:
        self.keyframes.append(kf)

    def keyframe(self, kf_id: int) -> MapKeyframe | None:
        """The keyframe ``kf_id`` of this segment (None if it is not one of them)."""
        return next((kf for kf in reversed(self.keyframes) if kf.kf_id == kf_id), None)

    def window(self, n: int) -> list[MapKeyframe]:
        """The last ``n`` keyframes, oldest first."""
        return self.keyframes[-n:]

    def point_ids_of(self, keyframes: list[MapKeyframe]) -> np.ndarray:
        """Ids of the live points observed by any of ``keyframes`` (sorted, unique)."""
        ids = np.concatenate([kf.point_ids[kf.point_ids >= 0] for kf in keyframes])
        ids = np.unique(ids)
        return ids[self.alive[ids]]

    def observations(self, keyframes: list[MapKeyframe]):
        """All observations by ``keyframes``: ``(cam [O], point_id [O], bearing [O, 3],
        keypoint [O])`` with ``cam`` indexing into ``keyframes``."""
        cams, pids, bearings, kps = [], [], [], []
        for k, kf in enumerate(keyframes):
            kp = np.flatnonzero(kf.point_ids >= 0)
            kp = kp[self.alive[kf.point_ids[kp]]]
            cams.append(np.full(len(kp), k))
            pids.append(kf.point_ids[kp])
            bearings.append(kf.features.bearings[kp])
            kps.append(kp)
        return (
            np.concatenate(cams),
            np.concatenate(pids),
            np.concatenate(bearings).reshape(-1, 3),
            np.concatenate(kps),
        )
