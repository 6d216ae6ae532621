# Minutes-scale worlds for the demo and quick experiments, full camera resolution.
# Eval traversals use conditions that no train traversal has (unseen-condition retrieval).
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
      train: [sunny_noon, overcast, dusk, rain, autumn, sunny_morning]
      eval: [winter, snow, night]
  largescale:
    route_length_m: 300
    traversals:
      train: [sunny_noon, overcast, dusk, autumn]
      eval: [winter, fog]
  multistory:
    route_length_m: 60
    traversals:
      train: [indoor_day, indoor_night, indoor_day]
      eval: [indoor_night, indoor_day]
