"""A dataset sequence out as a ROS bag, with the types and topics real drivers use.

::

    images/NNNNNN.{png,jpg}  -> /camera/image/compressed  sensor_msgs/CompressedImage (bytes as
                                                           they are, format "png" / "jpeg")
    poses_gt.tum             -> /camera/pose              geometry_msgs/PoseStamped (frame "map")
    scans/                   -> /velodyne_points          sensor_msgs/PointCloud2 (x y z intensity)

ROS 1 writes a ``.bag`` file, ROS 2 a bag folder (sqlite3, or mcap with ``storage="mcap"``).
Message times and header stamps are the frame times.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

import numpy as np

from ..dataset import Sequence
from ..errors import DataError
from ..geometry import tum_rows_from_poses
from ..progress import NoProgress, Progress
from . import messages as m
from .scans import SCAN_DIR, ScanFolder

log = logging.getLogger(__name__)

IMAGE_TOPIC = "/camera/image/compressed"
POSE_TOPIC = "/camera/pose"
LIDAR_TOPIC = "/velodyne_points"


class _BagOut:
    """One writer API over ``rosbags.rosbag1.Writer`` and ``rosbags.rosbag2.Writer``."""

    def __init__(self, path: Path, ros: Literal[1, 2], storage: str) -> None:
        from rosbags.typesys import Stores, get_typestore

        if ros == 1:
            from rosbags.rosbag1 import Writer

            self.store = get_typestore(Stores.ROS1_NOETIC)
            self.writer = Writer(path)
            self.serialize = self.store.serialize_ros1
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.store = get_typestore(Stores.ROS2_HUMBLE)
            self.writer = Writer(path, version=9, storage_plugin=plugin)
            self.serialize = self.store.serialize_cdr
        self.ros = ros
        self.types = self.store.types

    def header(self, t_sec: float, frame_id: str):
        t_ns = m.stamp_ns(t_sec)
        sec, nsec = divmod(t_ns, 1_000_000_000)
        Time = self.types["builtin_interfaces/msg/Time"]
        Header = self.types["std_msgs/msg/Header"]
        stamp = Time(sec=sec, nanosec=nsec)
        if self.ros == 1:
            return Header(seq=0, stamp=stamp, frame_id=frame_id)
        return Header(stamp=stamp, frame_id=frame_id)

    def connection(self, topic: str, msgtype: str):
        return self.writer.add_connection(topic, msgtype, typestore=self.store)

    def write(self, conn, t_sec: float, msg) -> None:
        self.writer.write(conn, m.stamp_ns(t_sec), self.serialize(msg, conn.msgtype))


def export_rosbag(
    sequence: Sequence,
    out: Path,
    ros: Literal[1, 2] = 1,
    storage: Literal["sqlite3", "mcap"] = "sqlite3",
    progress: Progress | None = None,
) -> Path:
    """Write ``sequence`` (images, ground truth if any, scans if any) as a bag -> ``out``."""
    out = Path(out)
    if out.exists():
        raise DataError(f"{out}: exists already; the bag writers never overwrite")
    scan_dir = sequence.root / SCAN_DIR
    scans = ScanFolder.open(scan_dir) if scan_dir.is_dir() else None
    bag = _BagOut(out, ros, storage)
    T = bag.types
    n_messages = len(sequence) + (len(scans) if scans else 0)
    advance = (progress or NoProgress()).task(f"export {sequence.name}", n_messages)
    with bag.writer:
        image_conn = bag.connection(IMAGE_TOPIC, m.COMPRESSED_IMAGE)
        pose_conn = bag.connection(POSE_TOPIC, m.POSE_STAMPED) if sequence.poses_gt else None
        rows = None if pose_conn is None else tum_rows_from_poses(sequence.poses_gt.T_world_cam)
        for i, t_sec in enumerate(sequence.t_sec):
            path = sequence.image_path(i)
            data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
            fmt = "png" if path.suffix == ".png" else "jpeg"
            msg = T[m.COMPRESSED_IMAGE](header=bag.header(t_sec, "camera"), format=fmt, data=data)
            bag.write(image_conn, t_sec, msg)
            if rows is not None:
                bag.write(pose_conn, t_sec, _pose_stamped(bag, t_sec, rows[i]))
            advance(1)
        if scans is not None:
            lidar_conn = bag.connection(LIDAR_TOPIC, m.POINT_CLOUD2)
            for k, t_sec in enumerate(scans.t_sec):
                bag.write(lidar_conn, t_sec, _pointcloud2(bag, t_sec, scans.load(k)))
                advance(1)
    log.info("exported %d frames of %s to %s", len(sequence), sequence.name, out)
    return out


def _pose_stamped(bag: _BagOut, t_sec: float, row: np.ndarray):
    """A ``PoseStamped`` of the TUM row ``x y z qx qy qz qw``."""
    T = bag.types
    position = T["geometry_msgs/msg/Point"](x=row[0], y=row[1], z=row[2])
    q = T["geometry_msgs/msg/Quaternion"](x=row[3], y=row[4], z=row[5], w=row[6])
    pose = T["geometry_msgs/msg/Pose"](position=position, orientation=q)
    return T[m.POSE_STAMPED](header=bag.header(t_sec, "map"), pose=pose)


def _pointcloud2(bag: _BagOut, t_sec: float, points: np.ndarray):
    """An unorganized ``PointCloud2`` of ``[N, 4]`` float32 x, y, z, intensity."""
    Field = bag.types["sensor_msgs/msg/PointField"]
    fields = [Field(name=n, offset=o, datatype=Field.FLOAT32, count=1) for n, o in m.XYZI_FIELDS]
    data = np.ascontiguousarray(points, dtype="<f4").view(np.uint8).reshape(-1)
    return bag.types[m.POINT_CLOUD2](
        header=bag.header(t_sec, "velodyne"),
        height=1,
        width=len(points),
        fields=fields,
        is_bigendian=False,
        point_step=m.XYZI_POINT_STEP,
        row_step=m.XYZI_POINT_STEP * len(points),
        data=data,
        is_dense=True,
    )
