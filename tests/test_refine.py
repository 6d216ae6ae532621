"""Pose refinement weights and the window bundle adjustment's bookkeeping: shuffled
observations, fixed cameras, the reported inlier order and covariance."""

import numpy as np

from i3dslam.geometry import make_pose, transform_points
from i3dslam.vo.refine import GroundConstraint, bundle_adjust, refine_pose


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def scene(n_points=200, n_cams=5, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-10, 10, (n_points, 3))
    T = np.stack([make_pose(np.eye(3), [0.5 * k, 0.1 * k, 0.0]) for k in range(n_cams)])
    return points, T


def test_zero_weight_points_do_not_move_the_pose_but_are_classified():
    points, T = scene()
    bearings = unit(transform_points(T[2], points))
    biased = points.copy()
    biased[:100] *= 0.9  # young points: depths shrunk towards the origin
    guess = T[2].copy()
    guess[:3, 3] += [0.03, -0.02, 0.01]
    weights = np.r_[np.zeros(100), np.ones(100)]
    T_ref, inlier = refine_pose(guess, biased, bearings, 0.5, 0.01, 8, weights)
    assert np.abs(T_ref - T[2]).max() < 1e-8  # the mature half alone gives the exact pose
    assert inlier[100:].all()
    T_all, _ = refine_pose(guess, biased, bearings, 0.5, 0.01, 8)
    assert np.abs(T_all - T[2]).max() > 1e-3  # with them, the pose is pulled off


def test_bundle_adjust_accepts_shuffled_observations_and_reports_them_in_order():
    points, T = scene()
    cams = np.repeat(np.arange(len(T)), len(points))
    pids = np.tile(np.arange(len(points)), len(T))
    bearings = np.concatenate([unit(transform_points(Tk, points)) for Tk in T])
    bearings[7] = -bearings[7]  # one outlier
    rng = np.random.default_rng(1)
    T0 = T.copy()
    T0[2:, :3, 3] += rng.normal(0, 0.02, (3, 3))
    X0 = points + rng.normal(0, 0.02, points.shape)
    fixed = np.array([True, True, False, False, False])
    shuffle = rng.permutation(len(cams))
    result = bundle_adjust(
        T0, X0, cams[shuffle], pids[shuffle], bearings[shuffle], fixed, 0.02, 0.005, 8
    )
    assert np.abs(result.T_cam_vo - T).max() < 1e-6
    assert np.abs(result.T_cam_vo[:2] - T0[:2]).max() == 0.0  # fixed cameras untouched
    assert np.flatnonzero(~result.inlier).tolist() == [int(np.flatnonzero(shuffle == 7)[0])]
    cov = result.covariance
    assert np.abs(cov[:12]).max() == 0.0 and np.abs(cov[:, :12]).max() == 0.0
    free = cov[12:, 12:]
    assert np.allclose(free, free.T) and np.linalg.eigvalsh(free).min() > 0


def scaled_walk(points):
    """Six upright cameras 1.6 m above the ground (VO frame z up) 1 m apart along x, seeing
    ``points`` ``[N, 3]``; returns the start state ``(T0, X0)``, the scene scaled 1.2 times
    about camera 0 (held fixed), which fits the bearings exactly, and the BA arguments after
    it (the observations' point ids second)."""
    # COLMAP camera frame (x right, y down, z forward) looking along +x, upright: up = -y
    R_cam_vo = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    T = np.stack([make_pose(R_cam_vo, -R_cam_vo @ [x, 0.0, 1.6]) for x in np.arange(6.0)])
    cams = np.repeat(np.arange(len(T)), len(points))
    pids = np.tile(np.arange(len(points)), len(T))
    bearings = np.concatenate([unit(transform_points(Tk, points)) for Tk in T])
    T0, X0 = T.copy(), 1.2 * points
    T0[:, :3, 3] *= 1.2  # the same scene, 1.2 times larger about camera 0 at the origin...
    T0[0] = T[0]
    T0[0, :3, 3] = -R_cam_vo @ [0.0, 0.0, 1.2 * 1.6]  # ...camera 0 included (held fixed)
    fixed = np.arange(len(T)) == 0
    return T0, X0, (cams, pids, bearings, fixed, 0.02, 0.005, 10)


def walls(rng, n=200):
    return np.c_[rng.uniform(-10, 15, n), rng.choice([-8.0, 8.0], n), rng.uniform(0, 6, n)]


def test_ground_constraint_restores_a_scale_the_bearings_cannot_see():
    """Cameras 1.6 m above ground points (VO frame z up) walking along x; with one camera
    fixed the bearings leave the scale free. Everything but the fixed camera scaled by 1.2
    about it fits the bearings exactly; the camera-height residuals bring it back."""
    rng = np.random.default_rng(4)
    ground = np.c_[rng.uniform(-10, 15, (300, 2)), np.zeros(300)]
    T0, X0, args = scaled_walk(np.r_[ground, walls(rng)])
    pids = args[1]
    free = bundle_adjust(T0, X0, *args)
    c = np.stack([-Tk[:3, :3].T @ Tk[:3, 3] for Tk in free.T_cam_vo])
    assert np.allclose(c[:, 0], 1.2 * np.arange(6.0), atol=1e-3)  # the bearings are content
    # the camera's height is 1.6 over its ground points (measured from -z: z is up here)
    is_ground = pids < len(ground)
    height = GroundConstraint(is_ground, np.array([0.0, 0.0, 1.0]), 1.2 * 1.6, 0.1, 1e-4)
    # with the reference height at the scaled value nothing moves...
    same = bundle_adjust(T0, X0, *args, ground=height)
    assert np.abs(same.T_cam_vo - T0).max() < 1e-6
    # ...and at 1.6 the free cameras come back to the true spacing
    height.height = 1.6
    fixed_scale = bundle_adjust(T0, X0, *args, ground=height)
    c = np.stack([-Tk[:3, :3].T @ Tk[:3, 3] for Tk in fixed_scale.T_cam_vo])
    steps = np.diff(c[1:, 0])
    assert np.allclose(steps, 1.0, atol=0.02), steps


def test_ground_gate_ignores_points_on_low_objects():
    """As above, but a third of the 'ground' points lie on objects 0.5 m high (benches,
    hedges: below the horizon, above the ground). Held to that mixed set (Huber, 4 sigma
    cut) the scale comes out too large; with the gate 1 sigma above the ground they drop out."""
    rng = np.random.default_rng(5)
    ground = np.c_[rng.uniform(-10, 15, (300, 2)), np.zeros(300)]
    benches = np.c_[rng.uniform(-10, 15, (150, 2)), np.full(150, 0.5)]
    T0, X0, args = scaled_walk(np.r_[ground, benches, walls(rng)])
    is_ground = args[1] < len(ground) + len(benches)
    up = np.array([0.0, 0.0, 1.0])

    def steps(gate_above):
        height = GroundConstraint(is_ground, up, 1.6, 0.16, 1e-4, gate_above)
        result = bundle_adjust(T0, X0, *args, ground=height)
        c = np.stack([-Tk[:3, :3].T @ Tk[:3, 3] for Tk in result.T_cam_vo])
        return np.diff(c[1:, 0])

    assert np.all(steps(4.0) > 1.01)  # the benches pull the ground up: scale too large
    assert np.allclose(steps(1.0), 1.0, atol=0.003)
