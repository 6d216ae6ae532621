"""Two-view geometry, features and refinement of the VO on exact synthetic data."""

import cv2
import numpy as np
import pycolmap
from helpers import random_poses
from scipy.spatial.transform import Rotation

from i3dslam.geometry import (
    bearing_to_pixel,
    invert_pose,
    latitude_mask,
    make_pose,
    pixel_to_bearing,
    transform_points,
)
from i3dslam.vo.config import InitConfig, MatchConfig
from i3dslam.vo.features import Features, OrbExtractor, feature_mask, hamming
from i3dslam.vo.refine import bundle_adjust, refine_pose, relative_covariance
from i3dslam.vo.two_view import absolute_pose, initialize, relative_pose, triangulate


def two_cameras(n=400, seed=0):
    """Points ``[n, 3]`` around camera 1 and the pose ``T_c2_c1`` of a second camera."""
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    points = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(3, 20, (n, 1))
    R = Rotation.from_rotvec([0.05, 0.4, -0.03]).as_matrix()
    return points, make_pose(R, np.array([0.6, -0.1, 0.3]))


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_relative_pose_recovers_rotation_exactly_and_translation_up_to_scale():
    points, T_c2_c1 = two_cameras()
    b1, b2 = unit(points), unit(transform_points(T_c2_c1, points))
    rel = relative_pose(b1, b2, np.radians(0.1))
    assert rel is not None and rel.inlier.all()
    assert np.abs(rel.T_c2_c1[:3, :3] - T_c2_c1[:3, :3]).max() < 1e-6
    t = T_c2_c1[:3, 3] / np.linalg.norm(T_c2_c1[:3, 3])
    assert np.abs(rel.T_c2_c1[:3, 3] - t).max() < 1e-6


def test_triangulate_is_exact_and_flags_bad_points():
    points, T_c2_c1 = two_cameras(seed=1)
    b1, b2 = unit(points), unit(transform_points(T_c2_c1, points))
    X, ok = triangulate(T_c2_c1, b1, b2, np.radians(0.5), np.radians(0.1))
    assert np.abs(X[ok] - points[ok]).max() < 1e-8 and ok.mean() > 0.8
    _, ok_flipped = triangulate(T_c2_c1, -b1, -b2, np.radians(0.5), np.radians(0.1))
    assert not ok_flipped.any()  # behind both cameras


def fake_features(bearings, descriptors):
    return Features(bearing_to_pixel(bearings, 1024, 512), bearings, descriptors)


def test_initialize_from_synthetic_correspondences():
    points, T_c2_c1 = two_cameras(n=300, seed=2)
    desc = np.random.default_rng(0).integers(0, 256, (300, 32), dtype=np.uint8)
    ref = fake_features(unit(points), desc)
    cur = fake_features(unit(transform_points(T_c2_c1, points)), desc)
    init = initialize(ref, cur, InitConfig(search_radius_deg=40.0), MatchConfig())
    assert init is not None
    assert np.abs(init.T_cur_ref[:3, :3] - T_c2_c1[:3, :3]).max() < 1e-6
    scale = np.linalg.norm(T_c2_c1[:3, 3])
    matched = np.flatnonzero(init.ref_point_ids >= 0)
    assert len(matched) > 200
    assert np.allclose(init.points_vo[init.ref_point_ids[matched]] * scale, points[matched])


def test_feature_mask_agrees_with_geometry():
    W, H = 256, 128
    assert np.array_equal(feature_mask(W, H, 60.0, -90.0), latitude_mask(W, H, 60.0))
    mask = feature_mask(W, H, 80.0, -30.0)
    centres = pixel_to_bearing(
        np.stack(np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5), -1), W, H
    )
    lat_deg = np.degrees(np.arcsin(-centres[..., 1]))
    assert np.array_equal(mask, (lat_deg >= -30.0) & (np.abs(lat_deg) <= 80.0))


def test_keypoint_bearings_match_pixels_and_pycolmap():
    rng = np.random.default_rng(0)
    image = (rng.uniform(0, 255, (64, 128)) > 128).astype(np.uint8) * 255
    image = np.repeat(np.kron(image, np.ones((8, 8), np.uint8))[:, :, None], 3, axis=2)
    W, H = 1024, 512
    feats = OrbExtractor(W, H, n_features=500, image_scale=0.5).extract(image)
    assert len(feats) > 100
    assert np.allclose(feats.bearings, pixel_to_bearing(feats.pixels, W, H), atol=1e-12)
    cam = pycolmap.Camera(model="EQUIRECTANGULAR", width=W, height=H, params=[W, H])
    du = np.abs(cam.img_from_cam(feats.bearings) - feats.pixels)
    du[:, 0] = np.minimum(du[:, 0], W - du[:, 0])
    assert du.max() < 1e-6
    lat_deg = np.degrees(np.arcsin(-feats.bearings[:, 1]))
    assert lat_deg.min() >= -45.5 and lat_deg.max() <= 65.5  # default masks
    assert np.array_equal(hamming(feats.descriptors, feats.descriptors), np.zeros(len(feats)))


def test_median_blur_keeps_specks_from_taking_the_keypoints():
    """Isolated 1-px bright dots (snowflakes at working size) are corners for FAST; with
    median_blur_px they vanish before detection, while blocky structure keeps its corners."""
    rng = np.random.default_rng(1)
    W, H = 1024, 512
    blocks = (rng.uniform(0, 255, (16, 32)) > 128).astype(np.uint8) * 120 + 60
    grey = np.kron(blocks, np.ones((16, 16), np.uint8))  # working size 512 x 256
    specks = grey.copy()
    rows, cols = rng.integers(0, 256, 3000), rng.integers(0, 512, 3000)
    specks[rows, cols] = 255
    plain = OrbExtractor(W, H, n_features=3000, speck_min_contrast=0)
    filtered = OrbExtractor(W, H, n_features=3000, median_blur_px=3, speck_min_contrast=0)
    n_structure = len(plain.extract(grey))
    assert len(plain.extract(specks)) > 2 * n_structure  # the dots take keypoints
    n_filtered = len(filtered.extract(specks))
    assert 0.5 * n_structure < n_filtered < 1.5 * n_structure


def test_speck_filter_drops_isolated_bright_dots_but_keeps_bright_corners():
    """speck_min_contrast drops keypoints brighter than their whole 3-4 px ring (flakes);
    the corners of bright blocks (part of the ring as bright) all stay."""
    rng = np.random.default_rng(1)
    W, H = 1024, 512
    blocks = (rng.uniform(0, 255, (16, 32)) > 128).astype(np.uint8) * 120 + 60
    grey = np.kron(blocks, np.ones((16, 16), np.uint8))  # working size 512 x 256
    specks = grey.copy()
    rows, cols = rng.integers(0, 256, 600), rng.integers(0, 512, 600)  # a snowfall's density
    specks[rows, cols] = 255
    plain = OrbExtractor(W, H, n_features=3000, speck_min_contrast=0)
    filtered = OrbExtractor(W, H, n_features=3000, speck_min_contrast=30)
    n_structure = len(plain.extract(grey))
    assert len(filtered.extract(grey)) == n_structure  # no specks: no corner lost
    assert len(plain.extract(specks)) > 3 * n_structure
    # what is left: dots within 4 px of another dot (a ring cannot tell them apart)
    assert n_structure <= len(filtered.extract(specks)) < 1.5 * n_structure


def test_a_fogged_frame_gets_its_corners_at_the_fallback_threshold():
    """A smooth texture squeezed into a sixth of its grey levels (fog): FAST at its
    threshold finds almost nothing; the fallback finds the corners again, while the frame's
    contrast (the quality gate) is measured on the frame itself and a frame with corners
    enough is left as it is."""
    rng = np.random.default_rng(2)
    W, H = 1024, 512
    noise = cv2.GaussianBlur(rng.uniform(0, 255, (256, 512)).astype(np.float32), (0, 0), 2.0)
    grey = cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    fogged = (150 + (grey.astype(np.int16) - 128) // 6).astype(np.uint8)
    plain = OrbExtractor(W, H, n_features=1000, fallback_fast_threshold=None)
    rescued = OrbExtractor(W, H, n_features=1000)  # the default fallback
    assert len(plain.extract(fogged)) < 100
    feats = rescued.extract(fogged)
    assert len(feats) > 900
    assert feats.contrast == plain.extract(fogged).contrast
    assert np.array_equal(rescued.extract(grey).descriptors, plain.extract(grey).descriptors)
    assert len(rescued.extract(np.zeros((H, W), np.uint8))) == 0  # black stays black


def observations(T_cam_vo, points, seed=0, noise_rad=0.0):
    rng = np.random.default_rng(seed)
    cams, pids, bearings = [], [], []
    for k, T in enumerate(T_cam_vo):
        b = unit(transform_points(T, points))
        b = unit(b + rng.normal(0, noise_rad, b.shape))
        cams.append(np.full(len(points), k))
        pids.append(np.arange(len(points)))
        bearings.append(b)
    return np.concatenate(cams), np.concatenate(pids), np.concatenate(bearings)


def test_pose_refinement_and_window_bundle_adjustment_converge():
    rng = np.random.default_rng(3)
    points = rng.uniform(-10, 10, (300, 3))
    T = np.stack([make_pose(np.eye(3), [0.4 * k, 0.0, 0.1 * k]) for k in range(5)])
    T[1:] = [p @ d for p, d in zip(T[1:], random_poses(4, seed=1, scale_m=0.0))]
    cams, pids, bearings = observations(T, points)
    T_guess = T[3].copy()
    T_guess[:3, 3] += [0.05, -0.03, 0.02]
    T_refined, inlier = refine_pose(T_guess, points, bearings[cams == 3], 0.01, 0.005)
    assert inlier.all() and np.abs(T_refined - T[3]).max() < 1e-8
    T0, X0 = T.copy(), points + rng.normal(0, 0.05, points.shape)
    T0[2:, :3, 3] += rng.normal(0, 0.03, (3, 3))
    fixed = np.array([True, True, False, False, False])
    result = bundle_adjust(T0, X0, cams, pids, bearings, fixed, 0.02, 0.005, iterations=8)
    assert np.abs(result.T_cam_vo - T).max() < 1e-6
    assert np.abs(result.points_vo - points).max() < 1e-5
    cov = relative_covariance(T[3], T[4], result.covariance[18:30, 18:30])
    assert cov.shape == (6, 6) and np.allclose(cov, cov.T)
    assert np.linalg.eigvalsh(cov).min() >= -1e-15
    assert np.allclose(invert_pose(invert_pose(T[4])), T[4])


def test_two_view_poses_need_the_minimum_inlier_count():
    """Few correspondences among outliers give no pose, not a random one."""
    points, T_c2_c1 = two_cameras(n=200, seed=4)
    b1, b2 = unit(points), unit(transform_points(T_c2_c1, points))
    rng = np.random.default_rng(4)
    b2_bad = b2.copy()
    b2_bad[12:] = unit(rng.normal(size=(188, 3)))  # 12 consistent matches, 188 random
    assert relative_pose(b1, b2, np.radians(0.1), min_inliers=150) is not None
    assert relative_pose(b1, b2_bad, np.radians(0.1)) is None  # default minimum (30)
    assert absolute_pose(b2, transform_points(T_c2_c1, points), np.radians(0.1)) is not None
    assert absolute_pose(b2_bad, transform_points(T_c2_c1, points), np.radians(0.1)) is None
    assert relative_pose(b1[:20], b2[:20], np.radians(0.1), min_inliers=21) is None
