# Online localization (i3dslam localize): VO -> i3dLoc descriptor -> retrieval -> iSAM2.
# `vo` and `backend` are the stages' own configs (configs/vo/default.yaml,
# configs/backend/default.yaml); keys left out take their defaults. Each run folder gets the
# resolved tree as localize_config.yaml. Measurements behind the values: docs/experiments.md.
vo:
  refine: {ground_start_keyframes: 3}  # the camera height (metric scale) after 3 keyframes
backend:
  scale_drift_sigma: 0.003     # log-scale random walk per keyframe (the VO holds its scale)
  gate_chi2: 7.81              # Mahalanobis^2 gate of a prior: p = 0.95 at 3 dof
retrieval:
  top_k: 10                    # candidates per query (re-ranking takes the first rerank.top_k)
  every_n_keyframes: 1         # query the map at every Nth keyframe
  search: global               # the whole map even with a prediction (local: only near it,
                               #   whose answers then agree with a wrong estimate too)
  search_radius_k_sigma: 3.0   # search local's radius: k x sqrt(largest eigenvalue of the
  search_radius_min_m: 25.0    #   predicted position covariance), clipped to [min, max]
  search_radius_max_m: 500.0
  global_when_unlocalized: true  # no prediction yet (segment not aligned): whole map
  global_fallback: true        # search local: nothing confident in the radius -> the whole map
  distinct_place_m: 5.0        # margin is taken to the best candidate this far from the best
  # re-rank the top_k candidates by score = distance - weight * NCC of the predicted range
  # image with each candidate's map projection (best yaw); top_k 0: descriptor order
  rerank: {top_k: 10, weight: 2.0}
  # a match another yaw 30+ deg off nearly equals gives no yaw of its own; resolve_ambiguous:
  # of its two yaws the one the VO's points fit in the map (map_scale) goes on, if only one does
  yaw: {min_peak_gap: 0.08, sigma_max_deg: 40.0, resolve_ambiguous: true}
  # the VO's metric scale from the map: its points against the matched keyframe's range image;
  # a prior whose points spread wider than max_spread_log (log ratio) is dropped: another place;
  # check_position_priors: on aligned segments priors without a yaw too, at the estimated yaw
  map_scale: {enabled: true, max_spread_log: 0.15, check_position_priors: true}
  # the n-th prior in a row from one map keyframe: its yaw sigma x sqrt(n) (its errors repeat)
  repeated_match: yaw
  max_descriptor_distance: 0.9  # best distance above this: no prior (2 keeps all)
  # retrieval confidence -> prior sigma, in metres: correct retrievals are a few metres off
  prior_sigma: {sigma_min_m: 3.0, sigma_max_m: 6.0, distance_ref: 1.0}
device: cpu                    # torch device of the descriptor model
threads: 1                     # torch threads: batch-1 inference does not gain from more
