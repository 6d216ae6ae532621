"""Robust Gauss-Newton pose refinement and a sliding-window bundle adjustment on the sphere.

Residuals are angular: an observed unit bearing ``b`` spans a tangent plane with basis
``(e1, e2)``; a point ``p_cam`` predicts ``r = [e1.p, e2.p] / (b.p)`` (about the angle in
radians, valid while ``b.p > 0``). Poses are ``T_cam_vo`` and are perturbed on the left,
``T <- Exp(xi) T`` with ``xi = (rho, phi)`` (translation, rotation) in the camera frame.
Huber weights make both solvers robust; the window BA uses the Schur complement on points.

Optionally (``GroundConstraint``) the window BA also holds the camera at a constant height
above the ground points it observes: a camera carried at a fixed height over locally flat
ground (a person, a robot) sees its own height in every ground point below it, which is the
one metric cue monocular VO has; without it the scale drifts by several percent over tens
of metres. Residual per ground observation ``r = up . (c_k - X_j) - height`` (VO units):
it depends on the camera centre and the point only, not on the camera's rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy import sparse

_MIN_DEPTH = 1e-6


def tangent_bases(bearings: np.ndarray) -> np.ndarray:
    """Unit bearings ``[N, 3]`` -> orthonormal tangent bases ``[N, 2, 3]``."""
    helper = np.where(np.abs(bearings[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(bearings, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(bearings, e1)
    return np.stack([e1, e2], axis=1)


def _skew(p: np.ndarray) -> np.ndarray:
    """``[N, 3]`` -> ``[N, 3, 3]`` cross-product matrices."""
    z = np.zeros(len(p))
    return np.stack(
        [z, -p[:, 2], p[:, 1], p[:, 2], z, -p[:, 0], -p[:, 1], p[:, 0], z], axis=1
    ).reshape(-1, 3, 3)


def residuals(p_cam: np.ndarray, bearings: np.ndarray, bases: np.ndarray):
    """Angular residuals ``[N, 2]``, ``d r / d p_cam`` ``[N, 2, 3]`` and a validity mask."""
    depth = np.einsum("ni,ni->n", bearings, p_cam)
    valid = depth > _MIN_DEPTH
    inv = 1.0 / np.where(valid, depth, 1.0)
    r = np.einsum("nki,ni->nk", bases, p_cam) * inv[:, None]
    J = (bases - r[:, :, None] * bearings[:, None, :]) * inv[:, None, None]
    return r, J, valid


def huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights ``[N]`` of the Huber loss with knee ``k`` on residual norms ``[N, 2]``."""
    norm = np.linalg.norm(r, axis=1)
    return np.where(norm <= k, 1.0, k / np.maximum(norm, 1e-12))


def retract(T_cam_vo: np.ndarray, xi: np.ndarray, exact: bool = True) -> np.ndarray:
    """``Exp(xi) T`` (first-order exponential) for one pose ``[4, 4]`` and ``xi`` ``[6]``.

    ``exact=False`` skips re-orthonormalizing the rotation (Rodrigues keeps it a rotation
    to rounding; inner loops re-orthonormalize once at their end)."""
    R = _rodrigues(xi[3:])
    out = np.eye(4)
    out[:3, :3] = R @ T_cam_vo[:3, :3]
    if exact:
        out[:3, :3] = orthonormalize(out[:3, :3])
    out[:3, 3] = R @ T_cam_vo[:3, 3] + xi[:3]
    return out


def _rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vector ``[3]`` -> rotation matrix ``[3, 3]`` (cheaper than scipy for one)."""
    theta = float(np.sqrt(rotvec @ rotvec))
    K = np.array(
        [[0.0, -rotvec[2], rotvec[1]], [rotvec[2], 0.0, -rotvec[0]], [-rotvec[1], rotvec[0], 0.0]]
    )
    if theta < 1e-8:
        return np.eye(3) + K
    K /= theta
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """The rotation ``[3, 3]`` nearest to ``R``: products of poses otherwise drift off SO(3),
    and ``invert_pose`` (a transpose) amplifies that frame after frame."""
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def pose_jacobian(p_cam: np.ndarray, J_p: np.ndarray) -> np.ndarray:
    """``d r / d xi`` ``[N, 2, 6]`` from ``d r / d p_cam`` ``[N, 2, 3]``."""
    return np.concatenate([J_p, np.cross(p_cam[:, None, :], J_p)], axis=2)  # -J_p [p]x


def refine_pose(
    T_cam_vo: np.ndarray,
    points_vo: np.ndarray,
    bearings: np.ndarray,
    max_error_rad: float,
    huber_rad: float,
    iterations: int = 8,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Robust pose-only refinement (map points fixed), with outlier rejection between rounds.

    ``points_vo`` ``[N, 3]`` and their observed bearings ``[N, 3]``, optional per-point
    ``weights`` ``[N]`` (>= 0; zero-weight points do not move the pose but are still
    classified). Returns the refined ``T_cam_vo`` and the inlier mask ``[N]`` (angular error
    below ``max_error_rad``).
    """
    bases = tangent_bases(bearings)
    inlier = np.ones(len(points_vo), bool)
    weights = np.ones(len(points_vo)) if weights is None else weights
    T = T_cam_vo.copy()
    for it in range(iterations):
        p_cam = points_vo @ T[:3, :3].T + T[:3, 3]
        r, J_p, valid = residuals(p_cam, bearings, bases)
        if it in (iterations // 2, iterations - 1) or it == 2:
            inlier = valid & (np.linalg.norm(r, axis=1) < max_error_rad)
        use = inlier & valid & (weights > 0)
        if use.sum() < 6:
            break
        J = pose_jacobian(p_cam[use], J_p[use]).reshape(-1, 6)
        w = np.repeat(huber_weights(r[use], huber_rad) * weights[use], 2)
        Jw = J.T * w
        H = Jw @ J + 1e-9 * np.eye(6)
        g = Jw @ r[use].reshape(-1)
        xi = -np.linalg.solve(H, g)
        T = retract(T, xi, exact=False)
        if it >= 2 and float(xi @ xi) < 1e-12:  # converged (after the first inlier check)
            break
    T[:3, :3] = orthonormalize(T[:3, :3])
    p_cam = points_vo @ T[:3, :3].T + T[:3, 3]
    r, _, valid = residuals(p_cam, bearings, bases)
    return T, valid & (np.linalg.norm(r, axis=1) < max_error_rad)


@dataclass
class GroundConstraint:
    """Ground observations ``is_ground`` ``[O]`` (bool, in the BA's observation order), the
    VO frame's unit ``up_vo`` ``[3]``, the camera ``height`` above them (VO units) and its
    per-observation ``sigma`` (VO units); residuals beyond ``4 sigma`` are ignored, and so
    are points more than ``gate_above`` sigma *above* the ground (on kerbs, benches, hedges,
    wall feet: below the horizon, not ground; the ground is the lowest surface, so nothing
    real lies far below it). ``weight`` scales the residuals into the angular ones' units."""

    is_ground: np.ndarray
    up_vo: np.ndarray
    height: float
    sigma: float
    weight: float
    gate_above: float = 4.0


@dataclass
class BAResult:
    """Refined window: ``T_cam_vo`` ``[K, 4, 4]``, ``points_vo`` ``[P, 3]``, the inlier mask
    of the observations ``[O]``, and the joint covariance ``[6K, 6K]`` of all poses in the
    ``xi`` parameterization (zero rows/columns for fixed poses; rad^2 and scale units^2)."""

    T_cam_vo: np.ndarray
    points_vo: np.ndarray
    inlier: np.ndarray
    covariance: np.ndarray


def bundle_adjust(
    T_cam_vo: np.ndarray,
    points_vo: np.ndarray,
    obs_cam: np.ndarray,
    obs_point: np.ndarray,
    obs_bearing: np.ndarray,
    fixed: np.ndarray,
    max_error_rad: float,
    huber_rad: float,
    iterations: int = 6,
    ground: GroundConstraint | None = None,
) -> BAResult:
    """Levenberg-Marquardt over poses ``[K, 4, 4]`` (``fixed`` ``[K]`` bool held still) and
    points ``[P, 3]``; observation ``o`` sees point ``obs_point[o]`` from camera
    ``obs_cam[o]`` along the unit bearing ``obs_bearing[o]`` ``[O, 3]``; ``ground`` adds the
    camera-height residuals (module docstring).

    The covariance is that of the last linearization (one step before the returned state,
    which moves it by a fraction of a percent) rather than of one more linearization."""
    K, P = len(T_cam_vo), len(points_vo)
    order = np.argsort(obs_cam, kind="stable")  # contiguous per camera: per-camera products
    obs_cam, obs_point, obs_bearing = obs_cam[order], obs_point[order], obs_bearing[order]
    g_obs = np.flatnonzero(ground.is_ground[order]) if ground is not None else np.zeros(0, int)
    bases = tangent_bases(obs_bearing)
    T, X = T_cam_vo.copy(), points_vo.copy()
    inlier = np.ones(len(obs_cam), bool)
    lam = 1e-4
    # Only free cameras are unknowns: fixed ones enter through Hpp alone.
    free_cams = np.flatnonzero(~fixed)
    F = len(free_cams)
    cam_to_free = np.full(K, -1)
    cam_to_free[free_cams] = np.arange(F)
    free_obs = ~fixed[obs_cam]
    f_cam = cam_to_free[obs_cam[free_obs]]
    f_bounds = np.searchsorted(f_cam, np.arange(F + 1))
    pairs, obs_pair = np.unique(obs_point[free_obs] * F + f_cam, return_inverse=True)
    q_point, q_cam = pairs // F, pairs % F
    # CSR patterns of Hcp [6F, 3P] (block q at camera q_cam, point q_point) and its transpose.
    rows = np.repeat(6 * q_cam[:, None] + np.arange(6), 3, axis=1).reshape(-1)
    cols = np.tile(3 * q_point[:, None] + np.arange(3), (1, 6)).reshape(-1)
    shape = (6 * F, 3 * P)
    hcp = _csr_pattern(rows, cols, shape)
    hcp_t = _csr_pattern(cols, rows, shape[::-1])
    diag = (np.arange(6 * F)[:, None], (6 * (np.arange(6 * F) // 6))[:, None] + np.arange(6))

    def linearize(T, X, inlier):
        R, t = T[obs_cam, :3, :3], T[obs_cam, :3, 3]
        p_cam = np.einsum("nij,nj->ni", R, X[obs_point]) + t
        r, J_p, valid = residuals(p_cam, obs_bearing, bases)
        use = inlier & valid
        w = huber_weights(r, huber_rad) * use
        cost = float(np.sum(w * np.minimum(np.linalg.norm(r, axis=1), 10.0) ** 2))
        g = _ground_terms(ground, g_obs, R, p_cam)
        if g is not None:
            cost += float(np.sum(g[2] * g[0] ** 2))
        return r, J_p, p_cam, R, valid, w, cost, g

    def normal_equations(r, J_p, p_cam, R, w, g):
        Jc = pose_jacobian(p_cam[free_obs], J_p[free_obs])  # [O', 2, 6]
        Jx = J_p @ R  # [O, 2, 3]
        JcT_w = Jc.transpose(0, 2, 1) * w[free_obs, None, None]
        JxT_w = Jx.transpose(0, 2, 1) * w[:, None, None]
        Hcc, gc = np.zeros((F, 6, 6)), np.zeros((F, 6))
        rc = r[free_obs]
        for f in range(F):  # small single-threaded GEMMs, cheaper than [O', 6, 6] blocks
            a, b = f_bounds[f], f_bounds[f + 1]
            JtW = JcT_w[a:b].transpose(1, 0, 2).reshape(6, -1)
            Hcc[f] = JtW @ Jc[a:b].reshape(-1, 6)
            gc[f] = JtW @ rc[a:b].reshape(-1)
        Hpp = _segment_sum(obs_point, JxT_w @ Jx, P)
        Hcp = _segment_sum(obs_pair, JcT_w @ Jx[free_obs], len(pairs))  # [Q, 6, 3]
        gp = _segment_sum(obs_point, (JxT_w @ r[:, :, None])[:, :, 0], P)
        if g is not None:  # d r / d c_k = up (through -u_k on rho), d r / d X_j = -up
            r_g, u, w_g = g
            up = ground.up_vo
            o = g_obs
            np.add.at(Hpp, obs_point[o], w_g[:, None, None] * np.outer(up, up))
            np.add.at(gp, obs_point[o], -(w_g * r_g)[:, None] * up)
            free_g = free_obs[o]
            f, og = cam_to_free[obs_cam[o][free_g]], o[free_g]
            wf, rf, uf = w_g[free_g], r_g[free_g], u[free_g]
            np.add.at(Hcc[:, :3, :3], f, wf[:, None, None] * np.einsum("ni,nj->nij", uf, uf))
            np.add.at(gc[:, :3], f, -(wf * rf)[:, None] * uf)
            pair = obs_pair[np.searchsorted(np.flatnonzero(free_obs), og)]
            np.add.at(Hcp[:, :3, :], pair, wf[:, None, None] * np.einsum("ni,j->nij", uf, up))
        return Hcc, Hpp, Hcp, gc, gp

    def solve(Hcc, Hpp, Hcp, gc, gp, lam):
        Hpp_d = Hpp + (lam * np.einsum("pii->pi", Hpp) + 1e-9)[:, :, None] * np.eye(3)
        Hpp_inv = np.linalg.inv(Hpp_d)
        # Sparse Schur complement on the free cameras (single-threaded scipy.sparse:
        # threaded dense BLAS stalls badly on a busy 2-core machine).
        Y = _csr_from(hcp, (Hcp @ Hpp_inv[q_point]).reshape(-1), shape)  # Hcp Hpp^-1
        Bt = _csr_from(hcp_t, Hcp.reshape(-1), shape[::-1])
        S = -(Y @ Bt).toarray()
        S[diag] += Hcc.reshape(6 * F, 6)
        rhs = -(gc.reshape(-1) - Y @ gp.reshape(-1))
        dc = _solve_spd(S + np.diag(lam * np.diag(S) + 1e-9), rhs)
        dp = -np.einsum("pij,pj->pi", Hpp_inv, gp + (Bt @ dc).reshape(P, 3))
        return dc.reshape(F, 6), dp, S

    state, S = linearize(T, X, inlier), None
    for it in range(iterations):
        r, J_p, p_cam, R, valid, w, cost, g = state
        if it == iterations // 2:  # drop outliers once, then converge without them
            inlier = valid & (np.linalg.norm(r, axis=1) < max_error_rad)
            state = linearize(T, X, inlier)
            r, J_p, p_cam, R, valid, w, cost, g = state
        dc, dp, S = solve(*normal_equations(r, J_p, p_cam, R, w, g), lam)
        T_new = T.copy()
        for f, k in enumerate(free_cams):
            T_new[k] = retract(T[k], dc[f], exact=False)
        X_new = X + dp
        new_state = linearize(T_new, X_new, inlier)
        if new_state[6] < cost:
            T, X, state, lam = T_new, X_new, new_state, max(lam / 10, 1e-7)
        else:
            lam *= 10
    for k in free_cams:
        T[k, :3, :3] = orthonormalize(T[k, :3, :3])
    r, J_p, p_cam, R, valid, w, _, _ = state
    inlier = valid & (np.linalg.norm(r, axis=1) < max_error_rad)
    sigma2 = _residual_variance(r[inlier])
    cov = np.zeros((6 * K, 6 * K))
    free = np.repeat(~fixed, 6)
    cov[np.ix_(free, free)] = sigma2 * _solve_spd(S + 1e-12 * np.eye(6 * F), np.eye(6 * F))
    inlier_in = np.empty_like(inlier)
    inlier_in[order] = inlier
    return BAResult(T, X, inlier_in, cov)


def _ground_terms(ground: GroundConstraint | None, g_obs, R, p_cam):
    """Ground residuals ``[G]``, the up axis in each observing camera ``u = R_k up`` ``[G, 3]``
    and IRLS weights ``[G]`` (Huber at 2 sigma, zero beyond 4 sigma or ``gate_above`` sigma
    above the ground); None without ground."""
    if ground is None or not len(g_obs):
        return None
    u = np.einsum("nij,j->ni", R[g_obs], ground.up_vo)
    r_g = -np.einsum("ni,ni->n", u, p_cam[g_obs]) - ground.height  # up . (c - X) - h
    n = np.abs(r_g) / ground.sigma
    w_g = ground.weight / ground.sigma**2 * np.where(n <= 2.0, 1.0, 2.0 / np.maximum(n, 1e-12))
    return r_g, u, w_g * (n < 4.0) * (r_g > -ground.gate_above * ground.sigma)


def _csr_pattern(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]):
    """CSR structure ``(indices, indptr, order)`` of distinct entries ``(rows, cols)``;
    ``values[order]`` are the CSR data of values given in the order of the entries."""
    m = sparse.csr_matrix((np.arange(1.0, len(rows) + 1), (rows, cols)), shape=shape)
    return m.indices, m.indptr, m.data.astype(np.int64) - 1


def _csr_from(pattern, values: np.ndarray, shape: tuple[int, int]) -> sparse.csr_matrix:
    indices, indptr, order = pattern
    return sparse.csr_matrix((values[order], indices, indptr), shape=shape)


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` for a symmetric positive (semi-)definite ``A`` ``[n, n]``: Cholesky (far
    cheaper here than LU or an eigendecomposition), least squares if it fails."""
    try:
        return scipy.linalg.cho_solve(scipy.linalg.cho_factor(A), b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=1e-12)[0]


def _segment_sum(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``out[i] = sum of values[index == i]`` for ``values`` ``[O, ...]`` -> ``[n, ...]``."""
    flat = values.reshape(len(values), -1)
    m = flat.shape[1]
    bins = (index[:, None] * m + np.arange(m)).reshape(-1)
    out = np.bincount(bins, weights=flat.reshape(-1), minlength=n * m)
    return out.reshape(n, *values.shape[1:])


def _residual_variance(r: np.ndarray) -> float:
    """Robust per-component variance of angular residuals (rad^2), from the MAD."""
    if len(r) < 10:
        return float(np.radians(0.1) ** 2)
    mad = np.median(np.abs(r - np.median(r, axis=0)))
    return float((1.4826 * mad) ** 2 + 1e-12)


def relative_covariance(
    T_cam_vo_prev: np.ndarray, T_cam_vo_cur: np.ndarray, cov_joint: np.ndarray
) -> np.ndarray:
    """Covariance ``[6, 6]`` of ``T_prev_cur`` in gtsam ``Pose3`` order (rot, trans), right
    perturbation, from the joint ``[12, 12]`` covariance of ``(xi_prev, xi_cur)``.

    With ``T_prev_cur = T_cam_vo_prev inv(T_cam_vo_cur)``, left perturbations of the two
    poses move it by ``eta = Ad(T_cur_prev) xi_prev - xi_cur`` on the right.
    """
    T_cur_prev = T_cam_vo_cur @ np.linalg.inv(T_cam_vo_prev)
    A = np.hstack([_adjoint(T_cur_prev), -np.eye(6)])
    cov = A @ cov_joint @ A.T
    order = [3, 4, 5, 0, 1, 2]
    return 0.5 * (cov + cov.T)[np.ix_(order, order)]


def _adjoint(T: np.ndarray) -> np.ndarray:
    """SE(3) adjoint for twists ordered (translation, rotation)."""
    R, t = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, 3:] = R
    Ad[:3, 3:] = _skew(t[None])[0] @ R
    return Ad
