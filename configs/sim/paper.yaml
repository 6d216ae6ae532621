# The i3dLoc paper's scale: Long-term campus 15 traversals (10 train / 5 eval),
# Large-scale 8 (6 / 2), Multistory 8 (6 / 2). Eval conditions are unseen in training
# outdoors; indoors only day and night exist, so both appear in both splits.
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
    route_length_m: 300
    traversals:
      train: [sunny_noon, overcast, dusk, rain, autumn, sunny_morning, sunny_noon, overcast,
              rain, autumn]
      eval: [night, snow, winter, fog, night]
  largescale:
    route_length_m: 1800
    traversals:
      train: [sunny_noon, overcast, dusk, rain, autumn, sunny_morning]
      eval: [winter, night]
  multistory:
    route_length_m: 120
    traversals:
      train: [indoor_day, indoor_night, indoor_day, indoor_night, indoor_day, indoor_night]
      eval: [indoor_day, indoor_night]
