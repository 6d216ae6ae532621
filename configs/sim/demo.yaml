# The demo: the campus world of the `small` preset (same seed -> same world and LiDAR map as
# the shipped checkpoint was trained on), with two new eval traversals under conditions the
# checkpoint never saw, cut to 60 s of walking each so that the demo takes minutes.
camera:
  width: 1024                 # equirect image width (px)
  height: 512                 # image height (px), width / 2
  rate_hz: 10.0               # camera frame rate
lidar:
  scan_spacing_m: 1.0         # one LiDAR scan accumulated per this much of the mapping route
  voxel_size_m: 0.1           # voxel size of map/map.pcd
max_frames_per_traversal: 600  # cut each traversal to this many frames
workers: 2                    # render processes
# per world: route length (m) and the conditions of its train / eval traversals,
# one traversal per entry
worlds:
  campus:
    route_length_m: 150
    traversals:
      train: []
      eval: [winter, snow]
