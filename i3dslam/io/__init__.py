"""Real recordings in and out: every importer writes the dataset format of ``i3dslam.dataset``.

One module per format: ``rosbag`` (ROS 1 / ROS 2 bags in), ``rosbag_export`` (a dataset
sequence out as a bag), ``messages`` (ROS message <-> array conversions both share),
``video`` (360-degree MP4 in), ``pointcloud`` (LiDAR maps in PCD, PLY, LAS/LAZ, E57, XYZ),
``scans`` (the per-sequence LiDAR scan folder), ``target`` (where an importer writes),
``lidar_odometry`` (kiss-icp: scans -> map), ``ground_planes`` (the ground kept out of
kiss-icp and held in a gtsam graph) and ``lidar_gt`` (scans registered to the map
-> the camera's ground truth).
"""
