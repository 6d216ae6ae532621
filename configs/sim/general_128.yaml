# Training samples at 128x128 (i3dslam samples): the worlds of general.yaml, rendered at twice
# the input size for models whose images enter at 2x the range size (transfer.image_scale: 2).
# Seeds: train / val / test are disjoint and avoid the benchmark worlds 0, 1 and 7.
camera:
  width: 768                # samples are rendered at 768x384 (30 deg = 64 columns) ...
  height: 384               # ... and area-averaged to the 128x128 input
  rate_hz: 10.0             # trajectory rate; only frames every data.sample_spacing_m render
lidar: {}                   # mapping LiDAR as in the small preset (VLP-16, 1 m scans, 0.1 m voxels)
data:
  sample_spacing_m: 2.0     # one sample per 2 m of walking per traversal
  max_range_m: 30.0         # range projection cut-off (normalizer), as DataConfig
  rotation_step_deg: 30.0   # 12 yaw rotations per sample
variety:
  enabled: true             # randomized buildings, vegetation, materials, camera height/tilt, exposure
input_size: 128             # images at 128x128 (image_scale 2 models); 64x64 models pool them
threads: 1                  # ray casting threads per process (1: one core)
worlds:
  campus:
    route_length_m: 150     # a closed loop of 150 m
    train_conditions: [sunny_noon, sunny_morning, overcast, dusk, rain, autumn]
    traversals_per_world: 3 # 3 of the 6 drawn per world seed
    eval_conditions: [winter, snow, night]  # val/test: unseen in training (as the small preset)
  largescale:
    route_length_m: 200     # street then trail
    train_conditions: [sunny_noon, sunny_morning, overcast, dusk, rain, autumn]
    traversals_per_world: 3
    eval_conditions: [winter, fog]
  multistory:
    route_length_m: 60      # four storeys of corridors and stairs
    train_conditions: [indoor_day, indoor_evening]
    traversals_per_world: 2
    eval_conditions: [indoor_night]
seeds:
  train:
    campus: [1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009, 1010, 1011, 1012,
             1013, 1014, 1015, 1016, 1017, 1018, 1019, 1020, 1021, 1022, 1023, 1024]
    largescale: [1101, 1102, 1103, 1104, 1105, 1106, 1107, 1108, 1109, 1110, 1111, 1112,
                 1113, 1114, 1115, 1116, 1117, 1118, 1119, 1120, 1121, 1122, 1123, 1124]
    multistory: [1201, 1202, 1203, 1204, 1205, 1206, 1207, 1208, 1209, 1210, 1211, 1212,
                 1213, 1214, 1215, 1216, 1217, 1218, 1219, 1220, 1221, 1222, 1223, 1224]
  val:
    campus: [2001, 2002, 2003]
    largescale: [2101, 2102, 2103]
    multistory: [2201, 2202, 2203]
  test:
    campus: [3001, 3002, 3003]
    largescale: [3101, 3102, 3103]
    multistory: [3201, 3202, 3203]
