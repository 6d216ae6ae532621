# The demo path at toy scale (the end-to-end smoke test): tiny campus, two day traversals.
camera:
  width: 256
  height: 128
  rate_hz: 5.0
lidar:
  azimuth_resolution_deg: 0.4
  scan_spacing_m: 2.0
  voxel_size_m: 0.2
max_frames_per_traversal: 40
workers: 1
worlds:
  campus:
    route_length_m: 40
    traversals:
      train: []
      eval: [sunny_noon, overcast]
