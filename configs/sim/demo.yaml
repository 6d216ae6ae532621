# The demo: the campus world of the `small` preset (same seed -> same world and LiDAR map as
# the shipped checkpoint was trained on), with two new eval traversals under conditions the
# checkpoint never saw, cut to 60 s of walking each so the whole demo stays under 5 minutes.
camera:
  width: 1024
  height: 512
  rate_hz: 10.0
lidar:
  scan_spacing_m: 1.0
  voxel_size_m: 0.1
max_frames_per_traversal: 600
workers: 2
worlds:
  campus:
    route_length_m: 150
    traversals:
      train: []
      eval: [winter, snow]
