# Monocular equirect VO (i3dslam vo, and `vo:` of a localize config). Angles in degrees.
# Pixel-bound thresholds are tuned for frames `reference_width` pixels wide and rescaled for
# other widths. Measurements behind the values: docs/experiments.md.
reference_width: 1024     # width the thresholds are tuned for (null: use them as written)
features:
  n_features: 1500        # ORB keypoints per frame, spread over a grid
  image_scale: 0.5        # ORB runs on the frame downscaled by this
  scale_factor: 1.2       # ORB pyramid scale step
  n_levels: 4             # ORB pyramid levels
  fast_threshold: 12      # FAST corner threshold (grey levels)
  grid_cols: 16           # keypoints are spread over a grid_cols x grid_rows grid
  grid_rows: 6
  pole_mask_lat_deg: 65.0      # keypoints beyond this |latitude| are dropped (stretched poles)
  bottom_mask_lat_deg: -45.0   # keypoints below this latitude are dropped (the carrier's body)
  median_blur_px: 0       # median filter (3 or 5 px) before corner detection; 0: off
  speck_min_contrast: 30  # drop keypoints on isolated bright spots (falling flakes); 0: off
  fallback_fast_threshold: 5  # frames with too few corners (fog) are detected again at this
  sparse_fraction: 0.5    # 'too few': below this share of n_features
quality:                  # frames rejected before tracking (reported LOST with the reason)
  min_contrast: 3.0       # std of grey levels: black, white and fogged-out frames fall below
  min_sharpness: 1.2      # mean |Laplacian|: heavy blur falls below
matching:
  max_hamming: 64         # largest accepted descriptor distance
  ratio: 0.85             # best / second-best distance ratio
  search_radius_deg: 3.0  # guided search around each predicted bearing
  wide_search_radius_deg: 8.0  # retry radius after a miss
  max_candidates: 8       # keypoints examined per prediction
init:                     # two-view initialization (essential matrix)
  search_radius_deg: 12.0      # matching window around each reference keypoint
  min_flow_deg: 1.0            # median bearing change before an attempt
  min_parallax_deg: 2.0        # median parallax of the inliers
  min_point_parallax_deg: 1.0  # parallax of each new point
  ransac_max_error_deg: 0.8    # essential-matrix inlier angle
  min_inliers: 120             # essential-matrix inliers, at least
  min_points: 80               # triangulated points with enough parallax, at least
  max_frames: 30               # replace a reference frame older than this
tracking:
  max_error_deg: 1.2            # angular inlier threshold of the pose
  huber_deg: 0.6                # robust-loss knee of pose and BA residuals
  pose_iterations: 8            # iterations of the robust pose-only refinement
  pnp_ransac_max_error_deg: 1.2 # threshold of the fallback PnP RANSAC
  min_inliers: 40               # fewer pose inliers = LOST
  min_features: 100             # fewer keypoints = LOST
  min_inlier_ratio: 0.3         # pose inliers / guided matches, at least
  max_rotation_jump_deg: 20.0   # refined pose vs constant-velocity prediction, at most
  max_translation_jump: 5.0     # ... in typical per-frame steps of the segment
  young_point_weight: 0.0       # pose weight of points seen by < mature_observations keyframes
  mature_observations: 3        #   (two-view depths are biased low and would shrink the scale)
keyframes:
  track_ratio: 0.5          # new keyframe when tracks fall below this share of the last one's
  min_interval: 3           # frames between keyframes, at least
  max_interval: 10          # frames between keyframes, at most
  min_parallax_deg: 0.3     # parallax a new point needs (a high bar biases depths low)
  triangulate_with: 2       # previous keyframes matched for new points
refine:                   # local bundle adjustment, on keyframes only
  window: 20              # keyframes in the BA (~20 m), fixed ones included
  n_fixed: 2              # oldest window keyframes held fixed (gauge)
  covisible: 20           # older keyframes observing window points join the BA, held fixed
  iterations: 4           # BA iterations per keyframe
  min_point_observations: 3     # keyframes that must see a point for it to join the BA
  # the camera is carried upright at a constant height over locally flat ground: the BA holds
  # its height above the ground points it sees (null: off, for drones, stairs, hills)
  ground_height_sigma: 0.1      # per ground point, relative to the height
  ground_min_depression_deg: 15 # points this far below the horizon count as ground
  ground_min_points: 30         # ground observations the first height measurement needs
  ground_start_keyframes: 10    # keyframes whose ground points fix the segment's height
  ground_gate_above_sigma: 1.0  # 'ground' points this many sigma above the ground are ignored
  ground_max_slope: 0.1         # keyframes climbing steeper (rise/run) ignore their ground points
  ground_slope_span: 2          # keyframes each side over which that slope is measured
