# Stairs and hills for the VO: a multistory traversal through all stairwells, by day and at
# night, and a largescale traversal of street and hilly trail (eval/bench_vo.py --data on it).
camera:
  width: 1024
  height: 512
  rate_hz: 10.0
lidar:
  scan_spacing_m: 1.0
  voxel_size_m: 0.1
workers: 2
worlds:
  multistory:
    route_length_m: 60  # built at the minimum length that reaches all four floors
    traversals:
      train: []
      eval: [indoor_day, indoor_night]
  largescale:
    route_length_m: 300  # 150 m of street, then the trail over hills
    traversals:
      train: []
      eval: [overcast]
