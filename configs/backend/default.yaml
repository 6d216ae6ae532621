# Factor-graph back end (i3dslam fuse --config, and the `backend:` part of a localize config).
# iSAM2 Sim(3) pose graph: VO steps as Between factors, map-frame position priors with a
# robust kernel and a Mahalanobis gate. Sigmas in metres / radians / VO units as named.
robust_kernel: cauchy          # cauchy | huber | none
kernel_param: 2.0              # kernel width, in sigmas of the prior
gate_chi2: 16.27               # Mahalanobis^2 gate of a prior (3 dof, p = 0.999)
gate_inflation_m: 2.0          # extra std in the gate (VO drift is under-estimated)
min_priors_for_alignment: 6    # priors buffered before a segment's RANSAC alignment
min_inliers_for_alignment: 5
ransac_inlier_threshold_m: 3.0 # plus 1 sigma of the prior
ransac_iterations: 200
alignment_window: 100          # most recent priors used to align a segment (enough to span
                               #   the ~30 m that pin the scale with 3-6 m priors)
min_spread_ratio: 0.03         # 2nd/1st singular value of the aligned VO positions
smoother_lag_keyframes: 300    # older keyframes are marginalized (0: keep all)
factorization: QR              # QR | CHOLESKY (QR survives gross outliers)
relinearize_threshold: 0.05
relinearize_skip: 10
partial_relinearization_check: true
odom_sigma_rot_rad: 0.01       # defaults when the odometry has no covariance
odom_sigma_trans_rel: 0.05     # fraction of the step length
odom_sigma_trans_floor: 0.01   # odometry units
scale_drift_sigma: 0.01        # log-scale random walk per keyframe (monocular)
metric_scale_sigma: 0.0001     # log-scale sigma for metric odometry
anchor_sigma_rot_rad: 0.5      # weak gauge prior of a newly aligned segment
anchor_sigma_trans_m: 10.0
anchor_sigma_log_scale: 0.5
relocalize: true               # cut a segment whose gated-out priors agree on another alignment
relocalize_min_offset_m: 10.0  #   that moves their keyframes at least this far
relocalize_support_ratio: 2.0  #   with this many times the priors accepted meanwhile
match_tolerance_sec: 0.05      # prior-to-odometry time matching (fuse)
retrieval_sigma:               # retrieval confidence -> prior sigma (localize)
  sigma_min_m: 1.0             # a perfectly confident match
  sigma_max_m: 25.0            # a barely distinctive one
  distance_ref: 1.2            # descriptor distance of zero confidence
  margin_ref: 0.2              # margin to the best other place for full trust
up_axis_cam: [0.0, -1.0, 0.0]  # the odometry body's up axis when carried level (COLMAP camera:
                               #   -y); [0, 0, 1] for a z-up robot / LiDAR frame; null: none
tilt_sigma_deg: 10.0           # weak prior keeping that axis near map +z (null: none)
max_alignment_rel_std: 0.1     # align once the priors pin the scale / heading this well
