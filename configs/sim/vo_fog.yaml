# The VO in fog (eval/bench_vo.py --data on it): one largescale fog traversal of 300 m at the
# tiny preset's camera and LiDAR (256x128 at 5 Hz), every frame kept.
camera:
  width: 256                  # equirect image width (px)
  height: 128                 # image height (px), width / 2
  rate_hz: 5.0                # camera frame rate
lidar:
  azimuth_resolution_deg: 0.4  # LiDAR horizontal step
  scan_spacing_m: 2.0         # one LiDAR scan accumulated per this much of the mapping route
  voxel_size_m: 0.2           # voxel size of map/map.pcd
workers: 1                    # render processes
worlds:
  largescale:
    route_length_m: 300       # 150 m of street, then the trail over hills
    traversals: {train: [], eval: [fog]}
