"""Routes and placement shared by the procedural worlds.

``Route`` answers "where is arc length ``s``, which way is forward/left there, how far is
this point from the path"; ``Placer`` accepts an object footprint only when it keeps its
clearance from the path and overlaps nothing placed before. Lateral offsets are signed:
positive to the left of the walking direction.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

ROUTE_SPACING_M = 0.5  # route_xyz of every world is resampled to at most this spacing


# --------------------------------------------------------------------------- routes


def polyline_arclength(points: np.ndarray, closed: bool) -> np.ndarray:
    """Cumulative arc length ``[N]`` (``[N + 1]`` when closed: the last entry closes the loop)."""
    pts = np.concatenate([points, points[:1]]) if closed else points
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_polyline(points: np.ndarray, spacing_m: float, closed: bool) -> np.ndarray:
    """Points ``[N, D]`` -> equally spaced points ``[M, D]`` at most ``spacing_m`` apart.

    Open polylines keep both end points; closed ones do not repeat the first point.
    """
    pts = np.asarray(points, dtype=np.float64)
    s = polyline_arclength(pts, closed)
    if closed:
        pts = np.concatenate([pts, pts[:1]])
    n = max(int(np.ceil(s[-1] / spacing_m)), 1)
    s_new = np.linspace(0.0, s[-1], n, endpoint=False) if closed else np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(s_new, s, pts[:, k]) for k in range(pts.shape[1])], axis=1)


class Route:
    """Arc-length parametrized walking path ``xyz`` ``[N, 3]`` (m); ``closed`` for loops."""

    def __init__(self, xyz: np.ndarray, closed: bool) -> None:
        self.xyz = np.asarray(xyz, dtype=np.float64)
        self.closed = closed
        self._s_ext = polyline_arclength(self.xyz, closed)
        self._pts_ext = np.concatenate([self.xyz, self.xyz[:1]]) if closed else self.xyz
        self.length_m = float(self._s_ext[-1])
        dense = resample_polyline(self.xyz[:, :2], 0.25, closed)
        self._tree = cKDTree(dense)

    def _wrap(self, s_m: np.ndarray) -> np.ndarray:
        s_m = np.asarray(s_m, dtype=np.float64)
        return np.mod(s_m, self.length_m) if self.closed else np.clip(s_m, 0.0, self.length_m)

    def point(self, s_m: np.ndarray) -> np.ndarray:
        """Centre-line points ``[M, 3]`` at arc lengths ``s_m`` ``[M]`` (wrapped or clipped)."""
        s = self._wrap(np.atleast_1d(s_m))
        return np.stack([np.interp(s, self._s_ext, self._pts_ext[:, k]) for k in range(3)], 1)

    def tangent_xy(self, s_m: np.ndarray, half_window_m: float = 1.0) -> np.ndarray:
        """Horizontal unit forward directions ``[M, 2]``, smoothed over ``+-half_window_m``."""
        s = np.atleast_1d(np.asarray(s_m, dtype=np.float64))
        d = self.point(s + half_window_m)[:, :2] - self.point(s - half_window_m)[:, :2]
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        return d / np.maximum(norm, 1e-9)

    def left_xy(self, s_m: np.ndarray, half_window_m: float = 1.0) -> np.ndarray:
        """Horizontal unit directions ``[M, 2]`` pointing to the left of the walking direction."""
        t = self.tangent_xy(s_m, half_window_m)
        return np.stack([-t[:, 1], t[:, 0]], axis=1)

    def yaw_rad(self, s_m: np.ndarray) -> np.ndarray:
        """Heading ``[M]`` of the path (counter-clockwise from world +x)."""
        t = self.tangent_xy(s_m)
        return np.arctan2(t[:, 1], t[:, 0])

    def offset_xy(self, s_m: np.ndarray, lateral_m: np.ndarray) -> np.ndarray:
        """Points ``[M, 2]`` at signed lateral offsets (positive = left) from the centre line."""
        s = np.atleast_1d(s_m)
        return self.point(s)[:, :2] + np.asarray(lateral_m, dtype=np.float64)[
            ..., None
        ] * self.left_xy(s)

    def distance_xy(self, points_xy: np.ndarray) -> np.ndarray:
        """Horizontal distance ``[M]`` (m) from points ``[M, 2]`` to the centre line."""
        return self._tree.query(np.asarray(points_xy).reshape(-1, 2))[0]


# --------------------------------------------------------------------------- placement


def rect_samples(
    center_xy: np.ndarray, length_m: float, width_m: float, yaw_rad: float, spacing_m: float = 0.5
) -> np.ndarray:
    """Points ``[M, 2]`` covering a rotated rectangle (border included) every ``spacing_m``."""
    u = np.linspace(-0.5, 0.5, max(int(np.ceil(length_m / spacing_m)), 1) + 1) * length_m
    v = np.linspace(-0.5, 0.5, max(int(np.ceil(width_m / spacing_m)), 1) + 1) * width_m
    uu, vv = np.meshgrid(u, v)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    local = np.stack([uu.ravel(), vv.ravel()], axis=1)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center_xy)[:2]


def disc_samples(center_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """Points ``[M, 2]`` covering a disc (its centre and two rings)."""
    ang = np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pts = np.concatenate([[[0.0, 0.0]], 0.5 * radius_m * ring, radius_m * ring])
    return pts + np.asarray(center_xy)[:2]


class Occupancy:
    """Boolean grid of claimed ground (``cell_m`` cells) over ``[xy_min, xy_max]``."""

    def __init__(self, xy_min: np.ndarray, xy_max: np.ndarray, cell_m: float = 0.5) -> None:
        self.origin = np.asarray(xy_min, dtype=np.float64)
        self.cell_m = cell_m
        shape = np.ceil((np.asarray(xy_max) - self.origin) / cell_m).astype(int) + 1
        self.grid = np.zeros(tuple(shape), dtype=bool)

    def _cells(self, points_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        ij = np.floor((np.asarray(points_xy).reshape(-1, 2) - self.origin) / self.cell_m)
        ij = ij.astype(np.int64)
        inside = (
            (ij >= 0).all(1) & (ij[:, 0] < self.grid.shape[0]) & (ij[:, 1] < self.grid.shape[1])
        )
        return ij[inside, 0], ij[inside, 1], bool(inside.all())

    def is_free(self, points_xy: np.ndarray) -> bool:
        """True when all points lie inside the grid on unclaimed cells."""
        i, j, all_inside = self._cells(points_xy)
        return all_inside and not self.grid[i, j].any()

    def mark(self, points_xy: np.ndarray) -> None:
        i, j, _ = self._cells(points_xy)
        self.grid[i, j] = True


class Placer:
    """Accepts footprints that keep a clearance from the route and overlap nothing placed."""

    def __init__(self, route: Route, occupancy: Occupancy) -> None:
        self.route = route
        self.occupancy = occupancy

    def claim(self, footprint_xy: np.ndarray, min_route_distance_m: float) -> bool:
        """Claim the footprint ``[M, 2]`` if it is free and far enough from the path."""
        if self.route.distance_xy(footprint_xy).min() < min_route_distance_m:
            return False
        if not self.occupancy.is_free(footprint_xy):
            return False
        self.occupancy.mark(footprint_xy)
        return True


def smooth_noise_1d(
    x: np.ndarray, rng: np.random.Generator, period_min: float, period_max: float, n: int = 4
) -> np.ndarray:
    """Smooth random signal in ``[-1, 1]`` over ``x`` ``[M]``: a sum of ``n`` sinusoids with
    periods in ``[period_min, period_max]`` (units of ``x``), normalized by their amplitudes."""
    periods = np.exp(rng.uniform(np.log(period_min), np.log(period_max), n))
    amps = rng.uniform(0.6, 1.0, n)
    phases = rng.uniform(0.0, 2.0 * np.pi, n)
    x = np.asarray(x, dtype=np.float64)
    out = (amps * np.sin(2.0 * np.pi * x[..., None] / periods + phases)).sum(-1)
    return out / amps.sum()
