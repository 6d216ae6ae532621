"""ORB keypoints on equirect images and the two descriptor matchers the VO uses.

Keypoints are kept as unit bearings in the camera frame (``i3dslam.geometry`` conventions),
so everything downstream is independent of the working resolution of the detector.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..geometry import latitude_mask, pixel_to_bearing
from .config import FeatureConfig

_SEAM_PAD_PX = 32  # wrap-around padding so that corners on the seam u = 0 = W are found


def _ring_kernel(r_in: float, r_out: float) -> np.ndarray:
    """``uint8`` structuring element: the pixels at distance ``[r_in, r_out]`` from the centre."""
    n = int(np.ceil(r_out))
    yy, xx = np.mgrid[-n : n + 1, -n : n + 1]
    dist = np.hypot(xx, yy)
    return ((dist >= r_in) & (dist <= r_out)).astype(np.uint8)


_SPECK_RING = _ring_kernel(3.0, 4.0)


@dataclass
class Features:
    """Keypoints of one frame.

    ``pixels`` ``[N, 2]`` continuous (u, v) at the full image resolution, ``bearings``
    ``[N, 3]`` unit vectors in the camera frame, ``descriptors`` ``[N, 32]`` uint8 ORB.
    ``contrast`` (std of grey levels) and ``sharpness`` (mean absolute Laplacian) describe
    the unmasked rows of the working image.
    """

    pixels: np.ndarray
    bearings: np.ndarray
    descriptors: np.ndarray
    contrast: float = 0.0
    sharpness: float = 0.0
    _tree: cKDTree | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.bearings)

    @property
    def tree(self) -> cKDTree:
        """KD-tree over ``bearings`` (chordal distance), built on first use."""
        if self._tree is None:
            self._tree = cKDTree(self.bearings)
        return self._tree


def feature_mask(
    width: int, height: int, pole_mask_lat_deg: float, bottom_mask_lat_deg: float
) -> np.ndarray:
    """``[H, W]`` bool, True where features may be detected (poles and bottom band masked)."""
    rows = np.arange(height, dtype=np.float64) + 0.5
    lat_deg = np.degrees((0.5 - rows / height) * np.pi)
    keep_bottom = np.repeat((lat_deg >= bottom_mask_lat_deg)[:, None], width, axis=1)
    return latitude_mask(width, height, pole_mask_lat_deg) & keep_bottom


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamming distances between ORB descriptors ``[..., 32]`` uint8 (broadcasting)."""
    x = np.bitwise_xor(a.view(np.uint64), b.view(np.uint64))
    return np.bitwise_count(x).sum(axis=-1, dtype=np.int32)


class OrbExtractor:
    """ORB on a downscaled grey image, spread over a grid, seam-aware."""

    def __init__(
        self,
        width: int,
        height: int,
        n_features: int = 1500,
        image_scale: float = 0.5,
        scale_factor: float = 1.2,
        n_levels: int = 4,
        fast_threshold: int = 12,
        grid_cols: int = 16,
        grid_rows: int = 6,
        pole_mask_lat_deg: float = 65.0,
        bottom_mask_lat_deg: float = -45.0,
        median_blur_px: int = 0,
        speck_min_contrast: int = 30,
        fallback_fast_threshold: int | None = 5,
        sparse_fraction: float = 0.5,
    ) -> None:
        self.width, self.height = width, height
        self.median_blur_px = median_blur_px
        self.speck_min_contrast = speck_min_contrast
        self.work_w = max(16, round(width * image_scale))
        self.work_h = max(8, round(height * image_scale))
        self.n_features = n_features
        self.grid = (grid_cols, grid_rows)

        def orb(threshold: int):
            return cv2.ORB_create(
                nfeatures=2 * n_features,
                scaleFactor=scale_factor,
                nlevels=n_levels,
                fastThreshold=threshold,
            )

        self.orb = orb(fast_threshold)
        # frames with fewer than min_corners (fog, dusk) are detected again, more leniently
        self.orb_sparse = None if fallback_fast_threshold is None else orb(fallback_fast_threshold)
        self.min_corners = sparse_fraction * n_features
        mask = feature_mask(self.work_w, self.work_h, pole_mask_lat_deg, bottom_mask_lat_deg)
        rows = np.flatnonzero(mask.any(axis=1))
        self.rows = slice(rows[0], rows[-1] + 1) if len(rows) else slice(0, self.work_h)
        # The padding only gives seam corners their neighbourhood: detect in the image proper.
        self.mask = np.pad(mask, ((0, 0), (_SEAM_PAD_PX, _SEAM_PAD_PX)), constant_values=False)
        self.mask = self.mask.astype(np.uint8) * 255

    def extract(self, image: np.ndarray) -> Features:
        """``[H, W, 3]`` uint8 RGB, or ``[h, w]`` uint8 grey (any size, e.g. already at the
        working size) -> ``Features`` (possibly empty, e.g. for a black frame)."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        if grey.shape != (self.work_h, self.work_w):
            grey = cv2.resize(grey, (self.work_w, self.work_h), interpolation=cv2.INTER_AREA)
        contrast, sharpness = self._quality(grey)
        padded = np.pad(grey, ((0, 0), (_SEAM_PAD_PX, _SEAM_PAD_PX)), mode="wrap")
        keypoints = self._detect(self.orb, padded)
        if len(keypoints) < self.min_corners and self.orb_sparse is not None:
            keypoints = self._detect(self.orb_sparse, padded)  # fog, dusk: weaker corners
        keypoints = self._spread(keypoints)
        keypoints, desc = self.orb.compute(padded, keypoints)
        if desc is None or len(keypoints) == 0:
            empty = np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 32), np.uint8)
            return Features(*empty, contrast, sharpness)
        # OpenCV puts pixel centres on integers; ours are at +0.5 (see geometry).
        uv_work = cv2.KeyPoint_convert(keypoints).astype(np.float64) + 0.5
        uv_work[:, 0] -= _SEAM_PAD_PX
        bearings = pixel_to_bearing(uv_work, self.work_w, self.work_h)
        pixels = uv_work * [self.width / self.work_w, self.height / self.work_h]
        return Features(pixels, bearings, np.ascontiguousarray(desc), contrast, sharpness)

    def _detect(self, orb, grey: np.ndarray) -> list:
        """Corners of the padded ``grey``: found on the median-filtered frame (no specks)
        where configured, isolated bright specks dropped."""
        detect_on = cv2.medianBlur(grey, self.median_blur_px) if self.median_blur_px else grey
        keypoints = orb.detect(detect_on, self.mask)
        if self.speck_min_contrast:
            keypoints = self._drop_specks(grey, keypoints)
        return keypoints

    def _quality(self, grey: np.ndarray) -> tuple[float, float]:
        """Contrast and sharpness of the rows where features may be detected."""
        band = grey[self.rows]
        _, std = cv2.meanStdDev(band)
        lap = cv2.Laplacian(band, cv2.CV_16S, ksize=1)
        return float(std[0, 0]), float(cv2.mean(cv2.convertScaleAbs(lap))[0])

    def _drop_specks(self, grey: np.ndarray, keypoints: list) -> list:
        """Keypoints that are not on an isolated bright spot: a falling flake is brighter
        than all of its surroundings (the ring 3-4 px around it), while any real corner,
        even a bright convex one, has part of that ring as bright as itself."""
        if not keypoints:
            return keypoints
        # pyramid keypoints land up to a pixel off the spot: its peak is the 3x3 maximum
        peak = cv2.dilate(grey, np.ones((3, 3), np.uint8))
        ring_max = cv2.dilate(grey, _SPECK_RING)
        uv = np.rint(cv2.KeyPoint_convert(keypoints)).astype(int)
        u = np.clip(uv[:, 0], 0, grey.shape[1] - 1)
        v = np.clip(uv[:, 1], 0, grey.shape[0] - 1)
        excess = peak[v, u].astype(np.int16) - ring_max[v, u]
        keep = np.flatnonzero(excess <= self.speck_min_contrast)
        return [keypoints[i] for i in keep.tolist()]

    def _spread(self, keypoints: list) -> list:
        """Keep the strongest ``n_features``, at most a fair share per grid cell first."""
        if len(keypoints) <= self.n_features:
            return keypoints
        pts = cv2.KeyPoint_convert(keypoints)
        response = np.fromiter((k.response for k in keypoints), np.float32, len(keypoints))
        cols, rows = self.grid
        cx = np.clip(((pts[:, 0] - _SEAM_PAD_PX) * cols / self.work_w).astype(int), 0, cols - 1)
        cy = np.clip((pts[:, 1] * rows / self.work_h).astype(int), 0, rows - 1)
        cell = cy * cols + cx
        order = np.lexsort((-response, cell))
        sorted_cell = cell[order]
        first = np.searchsorted(sorted_cell, sorted_cell, side="left")
        rank = np.empty(len(order), dtype=int)
        rank[order] = np.arange(len(order)) - first
        quota = max(1, self.n_features // (cols * rows))
        # Fair share per cell first, then the strongest of the rest.
        priority = np.where(rank < quota, 0, 1)
        keep = np.lexsort((-response, priority))[: self.n_features]
        return [keypoints[i] for i in keep.tolist()]


def get_orb_extractor(config: FeatureConfig, width: int, height: int) -> OrbExtractor:
    return OrbExtractor(width, height, **config.model_dump())


def match_guided(
    pred_bearings: np.ndarray,
    pred_desc: np.ndarray,
    frame: Features,
    radius_rad: float,
    max_hamming: int,
    ratio: float,
    max_candidates: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Match predictions to keypoints within ``radius_rad`` of where they should appear.

    ``pred_bearings`` ``[M, 3]`` unit bearings (camera frame of ``frame``), ``pred_desc``
    ``[M, 32]``. Returns index arrays ``(i_pred, i_frame)`` of equal length; every keypoint
    is used at most once (the closest descriptor wins).
    """
    n = len(frame)
    if n == 0 or len(pred_bearings) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    k = min(max_candidates, n)
    chord = 2.0 * np.sin(0.5 * radius_rad)
    _, idx = frame.tree.query(pred_bearings, k=k, distance_upper_bound=chord)
    idx = idx.reshape(len(pred_bearings), k)
    valid = idx < n
    desc = np.concatenate([frame.descriptors, np.zeros((1, 32), np.uint8)])
    dist = hamming(pred_desc[:, None, :], desc[np.minimum(idx, n)])
    dist = np.where(valid, dist, 1 << 20)
    order = np.argsort(dist, axis=1)
    rows = np.arange(len(idx))
    best, second = dist[rows, order[:, 0]], dist[rows, order[:, 1]] if k > 1 else None
    ok = best <= max_hamming
    if second is not None:
        ok &= best < ratio * second
    i_pred = rows[ok]
    i_frame = idx[rows, order[:, 0]][ok]
    return _unique_by_distance(i_pred, i_frame, best[ok])


def match_epipolar(
    frame1: Features,
    idx1: np.ndarray,
    frame2: Features,
    idx2: np.ndarray,
    T_2_1: np.ndarray,
    max_error_rad: float,
    max_hamming: int,
    ratio: float,
    k: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Match keypoints ``idx1`` of ``frame1`` to ``idx2`` of ``frame2`` (known ``T_2_1``).

    Each keypoint takes the closest of its ``k`` nearest descriptors that lies within
    ``max_error_rad`` of its epipolar great circle; the ratio test compares it with the
    next consistent candidate. Returns keypoint indices ``(i1, i2)`` into the frames.
    """
    if len(idx1) == 0 or len(idx2) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    k = min(k, len(idx2))
    # what BFMatcher.knnMatch computes, as arrays: no DMatch objects to unpack in Python
    dist, train = cv2.batchDistance(
        frame1.descriptors[idx1],
        frame2.descriptors[idx2],
        cv2.CV_32S,
        normType=cv2.NORM_HAMMING,
        K=k,
    )
    dist, train = dist.astype(np.int64), train.astype(np.int64)
    valid = train >= 0
    b2 = frame2.bearings[idx2][np.maximum(train, 0)]  # [M, k, 3]
    normals = np.cross(T_2_1[:3, 3], frame1.bearings[idx1] @ T_2_1[:3, :3].T)  # [M, 3]
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    off_plane = np.abs(np.einsum("mki,mi->mk", b2, normals))
    dist = np.where(valid & (off_plane < np.sin(max_error_rad)), dist, 1 << 20)
    order = np.argsort(dist, axis=1, kind="stable")
    rows = np.arange(len(idx1))
    best, second = dist[rows, order[:, 0]], dist[rows, order[:, 1]]
    ok = (best <= max_hamming) & (best < ratio * second)
    i1 = idx1[rows[ok]]
    i2 = idx2[train[rows, order[:, 0]][ok]]
    return _unique_by_distance(i1, i2, best[ok])


def _unique_by_distance(i1: np.ndarray, i2: np.ndarray, dist: np.ndarray):
    """Drop all but the closest match of every ``i2``."""
    order = np.lexsort((dist, i2))
    i2_sorted = i2[order]
    first = np.ones(len(order), bool)
    first[1:] = i2_sorted[1:] != i2_sorted[:-1]
    keep = order[first]
    return i1[keep], i2[keep]
