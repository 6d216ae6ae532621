# Held-out day traversals for choosing VO parameters without looking at the benchmark's
# nine: run with a seed other than the small preset's (e.g. --seed 1), which builds a new
# campus (layout, objects, textures) and new paths, under the day conditions where the
# VO target applies. eval/bench_vo.py --data on the result scores them like the nine.
camera:
  width: 1024
  height: 512
  rate_hz: 10.0
lidar:
  scan_spacing_m: 1.0
  voxel_size_m: 0.1
workers: 2
worlds:
  campus:
    route_length_m: 150
    traversals:
      train: []
      eval: [sunny_morning, sunny_noon, overcast, autumn]
