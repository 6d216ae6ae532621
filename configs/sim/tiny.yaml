# Seconds-scale worlds for tests and CI: low resolution, short routes, few frames.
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
    traversals: {train: [sunny_noon, overcast], eval: [night]}
  largescale:
    route_length_m: 40
    traversals: {train: [sunny_noon, overcast], eval: [fog]}
  multistory:
    route_length_m: 60
    traversals: {train: [indoor_day], eval: [indoor_night]}
