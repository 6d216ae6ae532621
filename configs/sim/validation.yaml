# Validation traversals for choosing hyperparameters (re-ranking weight, gates) without
# looking at the eval traversals: the campus world of the `small` preset (same seed -> same
# world and LiDAR map), two new traversals under conditions no train traversal has.
# Traversal indices from 9 on: the small preset uses 0-8, so their paths, motions and
# dynamic objects are new too.
camera:
  width: 1024
  height: 512
  rate_hz: 10.0
lidar:
  scan_spacing_m: 1.0
  voxel_size_m: 0.1
workers: 2
worlds:
  campus:
    route_length_m: 150
    traversals:
      train: []
      eval: [fog, night]
      first_index: 9
