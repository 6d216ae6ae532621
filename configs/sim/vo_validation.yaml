# Held-out day traversals for choosing VO parameters without looking at the benchmark's
# nine: run with a seed other than the small preset's (e.g. --seed 1), which builds a new
# campus (layout, objects, textures) and new paths, under the day conditions where the
# VO target applies. eval/bench_vo.py --data on the result scores them like the nine.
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
      eval: [sunny_morning, sunny_noon, overcast, autumn]
