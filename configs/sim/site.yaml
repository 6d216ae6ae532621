# A user's site in minutes (the fine-tuning benchmark, eval/bench_finetune.py): a world of a
# held-out seed with a few train traversals to fine-tune on and eval traversals under unseen
# conditions, at 256x128 and 5 Hz (the network sees 64x64; VO still tracks).
camera:
  width: 256                  # equirect image width (px)
  height: 128                 # image height (px), width / 2
  rate_hz: 5.0                # camera frame rate
lidar:
  scan_spacing_m: 1.0         # one LiDAR scan accumulated per this much of the mapping route
  voxel_size_m: 0.1           # voxel size of map/map.pcd (as the small preset)
workers: 2                    # render processes
# per world: route length (m) and the conditions of its train / eval traversals,
# one traversal per entry (eval conditions unseen in training, as configs/sim/general.yaml)
worlds:
  campus:
    route_length_m: 150
    traversals:
      train: [sunny_noon, dusk, rain]
      eval: [winter, snow, night]
  largescale:
    route_length_m: 200
    traversals:
      train: [sunny_noon, overcast, dusk]
      eval: [winter, fog]
  multistory:
    route_length_m: 60
    traversals:
      train: [indoor_day, indoor_evening, indoor_day]
      eval: [indoor_night, indoor_night]
