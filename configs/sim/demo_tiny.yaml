# The demo path at toy scale (the end-to-end smoke test): tiny campus, two day traversals.
camera:
  width: 256                  # equirect image width (px)
  height: 128                 # image height (px), width / 2
  rate_hz: 5.0                # camera frame rate
lidar:
  azimuth_resolution_deg: 0.4  # LiDAR horizontal step
  scan_spacing_m: 2.0         # one LiDAR scan accumulated per this much of the mapping route
  voxel_size_m: 0.2           # voxel size of map/map.pcd
max_frames_per_traversal: 40  # cut each traversal to this many frames
workers: 1                    # render processes
# per world: route length (m) and the conditions of its train / eval traversals,
# one traversal per entry
worlds:
  campus:
    route_length_m: 40
    traversals:
      train: []
      eval: [sunny_noon, overcast]
