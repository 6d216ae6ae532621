# Validation traversals for choosing hyperparameters (re-ranking weight, gates) without
# looking at the eval traversals: the campus world of the `small` preset (same seed -> same
# world and LiDAR map), two new traversals under conditions no train traversal has.
# Traversal indices from 9 on: the small preset uses 0-8, so their paths, motions and
# dynamic objects are new too.
camera:
  width: 1024                 # equirect image width (px)
  height: 512                 # image height (px), width / 2
  rate_hz: 10.0               # camera frame rate
lidar:
  scan_spacing_m: 1.0         # one LiDAR scan accumulated per this much of the mapping route
  voxel_size_m: 0.1           # voxel size of map/map.pcd
workers: 2                    # render processes
# per world: route length (m) and the conditions of its train / eval traversals,
# one traversal per entry
worlds:
  campus:
    route_length_m: 150
    traversals:
      train: []
      eval: [fog, night]
      first_index: 9          # index of the first traversal: new paths, motion, dynamic objects
