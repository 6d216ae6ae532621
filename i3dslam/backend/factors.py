"""gtsam building blocks of the Sim(3) pose graph: conversions, noise models, the prior factor.

A keyframe variable is a ``gtsam.Similarity3`` ``S_world_cam`` whose action
``S.transformFrom(p) = s (R p + t)`` maps a point in the camera frame, in VO units, to the
map frame in metres: ``R`` is ``R_world_cam``, ``s`` the metres per VO unit at that
keyframe, and the camera centre is ``s t``. Tangent order is ``[rot (3), trans (3),
log-scale (1)]`` with right perturbation ``S * Expmap(xi)``.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..geometry import make_pose, wrap_angle_rad, yaw_of_R_world_cam

SIM3_DIM = 7


def sim3_from_pose(T_world_cam: np.ndarray, scale: float) -> gtsam.Similarity3:
    """Metric pose ``[4, 4]`` and metres per VO unit -> ``Similarity3`` keyframe variable."""
    return gtsam.Similarity3(gtsam.Rot3(T_world_cam[:3, :3]), T_world_cam[:3, 3] / scale, scale)


def sim3_from_vo_step(T_prev_cur: np.ndarray) -> gtsam.Similarity3:
    """VO relative motion ``[4, 4]`` (VO units) -> the between measurement (scale ratio 1)."""
    return gtsam.Similarity3(gtsam.Rot3(T_prev_cur[:3, :3]), T_prev_cur[:3, 3], 1.0)


def pose_from_sim3(S_world_cam: gtsam.Similarity3) -> np.ndarray:
    """``Similarity3`` keyframe variable -> metric ``T_world_cam`` ``[4, 4]``."""
    return make_pose(S_world_cam.rotation().matrix(), center_of(S_world_cam))


def center_of(S_world_cam: gtsam.Similarity3) -> np.ndarray:
    """Camera centre in the map frame (m), ``[3]``."""
    return S_world_cam.scale() * np.asarray(S_world_cam.translation())


def center_jacobian(S_world_cam: gtsam.Similarity3) -> np.ndarray:
    """``d centre / d xi`` ``[3, 7]`` for the right perturbation ``S * Expmap(xi)``."""
    H = np.zeros((3, SIM3_DIM))
    H[:, 3:6] = S_world_cam.scale() * S_world_cam.rotation().matrix()
    return H


def position_cov_m2(S_world_cam: gtsam.Similarity3, cov_tangent: np.ndarray) -> np.ndarray:
    """Map-frame covariance ``[3, 3]`` (m^2) of the centre from a tangent covariance ``[7, 7]``."""
    H = center_jacobian(S_world_cam)
    return H @ cov_tangent @ H.T


def robust_noise(
    base: gtsam.noiseModel.Base, kernel: str, kernel_param: float
) -> gtsam.noiseModel.Base:
    """Wrap ``base`` in a Cauchy or Huber M-estimator (``kernel`` ``'none'``: unchanged)."""
    if kernel == "none":
        return base
    estimators = {
        "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
        "huber": gtsam.noiseModel.mEstimator.Huber,
    }
    return gtsam.noiseModel.Robust.Create(estimators[kernel].Create(kernel_param), base)


def position_prior_factor(
    key: int, position_world_m: np.ndarray, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Unary factor ``centre(S_world_cam) - position_world_m`` (a GPSFactor for Sim(3))."""
    measured = np.asarray(position_world_m, dtype=np.float64).copy()

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        S = values.atSimilarity3(this.keys()[0])
        if H is not None:
            H[0] = center_jacobian(S)
        return center_of(S) - measured

    return gtsam.CustomFactor(noise, [key], error)


def up_direction_factor(
    key: int, up_cam: np.ndarray, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Unary factor: the camera's up axis ``up_cam`` ``[3]`` (camera frame) points along map
    ``+z``; error = horizontal part of ``R_world_cam @ up_cam`` (2-d, ~ tilt in radians)."""
    u = np.asarray(up_cam, dtype=np.float64) / np.linalg.norm(up_cam)
    skew_u = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        R = values.atSimilarity3(this.keys()[0]).rotation().matrix()
        if H is not None:
            J = np.zeros((2, SIM3_DIM))
            J[:, :3] = (-R @ skew_u)[:2]  # d(R Exp(w) u)/dw = -R [u]x
            H[0] = J
        return (R @ u)[:2]

    return gtsam.CustomFactor(noise, [key], error)


def yaw_jacobian(S_world_cam: gtsam.Similarity3) -> np.ndarray:
    """``d yaw / d xi`` ``[1, 7]`` of ``geometry.yaw_of_R_world_cam`` (the optical axis'
    heading about map ``+z``) for the right perturbation ``S * Expmap(xi)``."""
    R = S_world_cam.rotation().matrix()
    f = R[:, 2]  # optical axis in the map; d(R Exp(w) e_z)/dw = -R [e_z]x
    d_yaw_d_f = np.array([-f[1], f[0], 0.0]) / max(f[0] ** 2 + f[1] ** 2, 1e-12)
    skew_z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    H = np.zeros((1, SIM3_DIM))
    H[0, :3] = d_yaw_d_f @ (-R @ skew_z)
    return H


def yaw_prior_factor(
    key: int, yaw_world_rad: float, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Unary factor: the camera's map-frame yaw (``geometry.yaw_of_R_world_cam``) minus
    ``yaw_world_rad``, wrapped to ``[-pi, pi)`` (1-d, radians)."""
    measured = float(yaw_world_rad)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        S = values.atSimilarity3(this.keys()[0])
        if H is not None:
            H[0] = yaw_jacobian(S)
        yaw = yaw_of_R_world_cam(S.rotation().matrix())
        return np.array([float(wrap_angle_rad(yaw - measured))])

    return gtsam.CustomFactor(noise, [key], error)


def log_scale_prior_factor(
    key: int, metres_per_unit: float, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Unary factor ``log(scale(S_world_cam)) - log(metres_per_unit)`` (1-d): a metric scale
    measured at that keyframe (e.g. the carrying height over the VO's height)."""
    measured = float(np.log(metres_per_unit))
    H_scale = np.zeros((1, SIM3_DIM))
    H_scale[0, 6] = 1.0  # S * Exp(xi) scales by exp(xi[6])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        S = values.atSimilarity3(this.keys()[0])
        if H is not None:
            H[0] = H_scale
        return np.array([np.log(S.scale()) - measured])

    return gtsam.CustomFactor(noise, [key], error)


def between_noise(cov_prev_cur: np.ndarray, log_scale_sigma: float) -> gtsam.noiseModel.Base:
    """VO covariance ``[6, 6]`` (Pose3 tangent, VO units) + log-scale walk -> a 7-d model."""
    cov = np.zeros((SIM3_DIM, SIM3_DIM))
    cov[:6, :6] = cov_prev_cur
    cov[6, 6] = log_scale_sigma**2
    return gtsam.noiseModel.Gaussian.Covariance(cov)


def default_vo_cov(
    T_prev_cur: np.ndarray, sigma_rot_rad: float, sigma_trans_rel: float, sigma_trans_floor: float
) -> np.ndarray:
    """Diagonal ``[6, 6]`` covariance of a VO step whose translation sigma grows with its length."""
    sigma_trans = max(sigma_trans_floor, sigma_trans_rel * float(np.linalg.norm(T_prev_cur[:3, 3])))
    return np.diag([sigma_rot_rad**2] * 3 + [sigma_trans**2] * 3)
