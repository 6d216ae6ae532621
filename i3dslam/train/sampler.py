"""Tuples ``S = [S_a, {S_rot}, {S_pos}, {S_neg}]`` from ``TrainingSamples``, and hard negatives.

Samples of one world share a frame; samples of different worlds never meet in a distance:
each world has its own KD-tree. Positives come from the anchor's world and another
traversal within ``d_pos_m``; a negative is any sample of another world, or one of the
anchor's world beyond ``d_neg_m``. Negatives are drawn by rejection over all samples (no
per-sample list of all negatives: that would be ``O(S^2)`` memory for tens of worlds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import DataError
from .tuples import TrainingSamples


@dataclass
class TupleIndices:
    """Sample and rotation indices of a batch of tuples: anchor ``[B]``, rotated ``[B, R]``,
    positives ``[B, P]`` and negatives ``[B, N]``, each as ``(sample, rotation)`` arrays."""

    anchor: tuple[np.ndarray, np.ndarray]
    rotated: tuple[np.ndarray, np.ndarray]
    positives: tuple[np.ndarray, np.ndarray]
    negatives: tuple[np.ndarray, np.ndarray]


class TupleSampler:
    """Draws tuples from ``TrainingSamples``; anchors are the samples with enough of both."""

    def __init__(
        self,
        samples: TrainingSamples,
        d_pos_m: float,
        d_neg_m: float,
        n_rot: int = 1,
        n_pos: int = 1,
        n_neg: int = 2,
    ) -> None:
        self.samples = samples
        self.n_rot, self.n_pos, self.n_neg = n_rot, n_pos, n_neg
        S, seq, world = len(samples), samples.sequence_index, samples.world_index
        self.positives: list[np.ndarray] = [np.zeros(0, np.int64)] * S
        self.not_far: list[np.ndarray] = [np.zeros(0, np.int64)] * S  # same world, <= d_neg_m
        for w in np.unique(world):
            members = np.flatnonzero(world == w)
            xyz = samples.positions_xyz[members]
            tree = cKDTree(xyz)
            near = tree.query_ball_point(xyz, d_pos_m)
            not_far = tree.query_ball_point(xyz, d_neg_m)
            for k, i in enumerate(members):
                js = members[np.asarray(near[k], np.int64)]
                self.positives[i] = js[seq[js] != seq[i]]
                self.not_far[i] = np.sort(members[np.asarray(not_far[k], np.int64)])
        n_negatives = np.asarray([S - len(nf) for nf in self.not_far])
        ok = (n_negatives > 0) & ((n_pos == 0) | np.asarray([len(p) > 0 for p in self.positives]))
        self.anchors = np.flatnonzero(ok).astype(np.int64)
        if not len(self.anchors):
            raise DataError(
                f"no training tuples: no sample has a positive of another traversal within "
                f"{d_pos_m} m and a negative beyond {d_neg_m} m (dataset too small?)"
            )
        self.hard_negatives: list[np.ndarray] | None = None

    def is_negative(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether sample ``j`` is a negative of sample ``i`` (index arrays of one shape)."""
        i, j = np.broadcast_arrays(np.asarray(i), np.asarray(j))
        out = np.ones(i.shape, bool)
        for a in np.unique(i):
            at = i == a
            nf = self.not_far[a]  # sorted, never empty: holds a itself
            k = np.searchsorted(nf, j[at]).clip(max=len(nf) - 1)
            out[at] = nf[k] != j[at]
        return out

    def random_negatives(self, a: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` negatives of sample ``a``, uniform over all of them (with replacement)."""
        out = np.zeros(0, np.int64)
        while len(out) < n:
            draw = rng.integers(0, len(self.samples), 2 * n + 4)
            out = np.concatenate([out, draw[self.is_negative(np.full(len(draw), a), draw)]])
        return out[:n]

    def set_hard_negatives(self, hard: list[np.ndarray] | None) -> None:
        """Per sample, negatives ordered hardest first (from ``hard_negative_candidates``)."""
        self.hard_negatives = hard

    def sample(self, anchors: np.ndarray, rng: np.random.Generator) -> TupleIndices:
        B, R = len(anchors), self.samples.n_rotations
        rot_a = rng.integers(0, R, B)
        # Other rotations of the anchor: distinct offsets from the anchor's rotation.
        n_rot = min(self.n_rot, R - 1)
        offsets = np.zeros((B, n_rot), np.int64)
        for b in range(B if n_rot else 0):
            offsets[b] = rng.choice(np.arange(1, R), n_rot, replace=False)
        rot_r = (rot_a[:, None] + offsets) % R
        pos = (
            np.stack([rng.choice(self.positives[a], self.n_pos) for a in anchors])
            if self.n_pos
            else np.zeros((B, 0), np.int64)
        )
        neg = (
            np.stack([self._negatives(a, rng) for a in anchors])
            if self.n_neg
            else np.zeros((B, 0), np.int64)
        )
        return TupleIndices(
            (anchors, rot_a),
            (np.repeat(anchors[:, None], rot_r.shape[1], 1), rot_r),
            (pos, rng.integers(0, R, pos.shape)),
            (neg, rng.integers(0, R, neg.shape)),
        )

    def _negatives(self, a: int, rng: np.random.Generator) -> np.ndarray:
        if self.hard_negatives is None or not len(self.hard_negatives[a]):
            return self.random_negatives(a, self.n_neg, rng)
        n_hard = (self.n_neg + 1) // 2  # the rest stay random: hard-only mining collapses
        hard = rng.choice(self.hard_negatives[a], n_hard)
        return np.concatenate([hard, self.random_negatives(a, self.n_neg - n_hard, rng)])


def hard_negative_candidates(
    sampler: TupleSampler,
    desc_image: np.ndarray,
    desc_range: np.ndarray,
    pool: int,
    chunk: int = 1024,
) -> list[np.ndarray]:
    """Per sample, its ``pool`` negatives whose range descriptors are nearest to the sample's
    image descriptor (the confusions that cross-domain retrieval would make), in chunks of
    ``chunk`` anchors (memory ``chunk x S``, not ``S x S``).

    Args:
        desc_image, desc_range: ``[S, D]`` descriptors of all samples (rotation 0).
    """
    S = len(desc_image)
    out: list[np.ndarray] = []
    for start in range(0, S, chunk):
        sims = desc_image[start : start + chunk] @ desc_range.T  # [c, S]
        for k in range(len(sims)):
            sims[k, sampler.not_far[start + k]] = -np.inf  # not negatives
        k_pool = min(pool, S)
        top = np.argpartition(-sims, k_pool - 1, axis=1)[:, :k_pool]
        for k, row in enumerate(top):
            out.append(row[np.isfinite(sims[k, row])].astype(np.int64))
    return out
