# Monocular equirect VO (i3dslam vo). Pixel-bound thresholds below are tuned for frames
# `reference_width` pixels wide; other widths rescale them automatically (set
# reference_width: null to use the values exactly as written). Angles in degrees.
reference_width: 1024
features:
  n_features: 1500        # ORB keypoints per frame, spread over a grid
  image_scale: 0.5        # ORB runs on the frame downscaled by this
  scale_factor: 1.2
  n_levels: 4
  fast_threshold: 12
  grid_cols: 16
  grid_rows: 6
  pole_mask_lat_deg: 65.0
  bottom_mask_lat_deg: -45.0   # hides the carrier's body
  # Median filter (3 or 5 px) before corner detection, descriptors still on the frame:
  # falling snow's flakes stop taking keypoints (eval/bench_vo.py, snow: keyframes 312 ->
  # ~210, 13.5 -> 20 fps per CPU s) but fine ground texture goes too (RPE %/10 m sunny_noon
  # 1.25 -> 1.08, overcast 1.02 -> 0.88, snow 1.36 -> 1.54, winter 1.21 -> 2.71). Off.
  median_blur_px: 0
  # Keypoints on an isolated bright spot (brighter by this many grey levels than every pixel
  # 3-4 px around it: a falling flake; a real corner, even a bright one, has part of that
  # ring as bright) are dropped before the grid spread. Snow: keyframes 314 -> 241, RPE
  # 1.13 -> 1.07 %/10 m; < 1 % of the keypoints of the other conditions go; mean RPE over
  # the nine campus_small traversals 1.58 -> 1.50 % (eval/bench_vo.py, session 5, off -> on
  # on the same code). 0: off.
  speck_min_contrast: 30
quality:                  # frames rejected before tracking (reported LOST with the reason)
  min_contrast: 3.0       # std of grey levels: black, white and fogged-out frames fall below
  min_sharpness: 1.2      # mean |Laplacian|: heavy blur falls below
matching:
  max_hamming: 64
  ratio: 0.85
  search_radius_deg: 3.0
  wide_search_radius_deg: 8.0
  max_candidates: 8
init:                     # two-view initialization (essential matrix)
  search_radius_deg: 12.0
  min_flow_deg: 1.0
  min_parallax_deg: 2.0
  min_point_parallax_deg: 1.0
  ransac_max_error_deg: 0.8
  min_inliers: 120
  min_points: 80
  max_frames: 30
tracking:
  max_error_deg: 1.2
  huber_deg: 0.6
  pose_iterations: 8
  pnp_ransac_max_error_deg: 1.2
  min_inliers: 40               # fewer pose inliers = LOST
  min_features: 100             # fewer keypoints = LOST
  min_inlier_ratio: 0.3         # pose inliers / guided matches, at least
  max_rotation_jump_deg: 20.0   # refined pose vs constant-velocity prediction
  max_translation_jump: 5.0     # ... in typical per-frame steps of the segment
  young_point_weight: 0.0       # points seen by < mature_observations keyframes: depths
  mature_observations: 3        # biased low (two-view), they would shrink the scale
keyframes:
  track_ratio: 0.5
  min_interval: 3
  max_interval: 10
  min_parallax_deg: 0.3     # low: a high bar biases depths low -> scale drift
  triangulate_with: 2
refine:                   # local bundle adjustment, on keyframes only
  window: 20              # ~20 m of keyframes: scale drifts about half as fast as with 10
  n_fixed: 2
  covisible: 20           # older keyframes observing window points join the BA, held fixed
  iterations: 4
  min_point_observations: 3   # two-view points wait for a third keyframe (see tracking)
  # The camera is carried upright at a constant height over locally flat ground (a person,
  # a robot): the BA holds its height above the ground points it sees, the one metric cue
  # monocular VO has (sunny_noon RPE 2.31 -> 1.25 %/10 m). null switches it off (drones,
  # stairs, hilly ground).
  ground_height_sigma: 0.1      # per ground point, relative to the height
  ground_min_depression_deg: 8  # points this far below the horizon count as ground
  ground_start_keyframes: 10    # keyframes whose ground points fix the segment's height
  # 'Ground' points more than this many sigma above the ground are on low objects (kerbs,
  # benches, hedges, wall feet below the horizon) and are left out; the height is that of
  # the lowest dense layer. RPE %/10 m over the nine campus_small traversals and four
  # held-out day ones (data/campus_vo_val, seed 1), 4 (off) -> 1: mean 1.49 -> 1.44, worst
  # 2.28 -> 1.95 (sunny_morning 2.11 -> 1.21); 0.75: mean 1.47, worst 2.04 (autumn); 1.5
  # put sunny_morning at 3.91 %. Single traversals still move by ~0.5 under such changes.
  ground_gate_above_sigma: 1.0
