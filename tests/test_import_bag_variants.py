"""Bags as drivers and recorders write them: ROS 1 bz2 / lz4 chunks, ROS 2 sqlite3 and mcap
with zstd per file or per message, raw image encodings with row padding, CompressedImage
``format`` strings, PointCloud2 layouts of Velodyne, Ouster, Hesai and Livox-like drivers,
organized and big-endian clouds, zero and non-increasing header stamps (the frame and pose
handling of ``i3dslam/io/bag_sinks.py``, through ``import_rosbag``)."""

import cv2
import numpy as np
import pytest
from bag_writers import bag_writer, header

from i3dslam.dataset import Sequence
from i3dslam.io.rosbag import import_rosbag
from i3dslam.io.scans import SCAN_DIR, ScanFolder

W, H = 16, 8
CAM, LIDAR = "/cam", "/points"
RGB = np.random.default_rng(1).integers(0, 255, (H, W, 3), dtype=np.uint8)


def write_bag(path, ros=2, storage="sqlite3", compression=None, images=(), clouds=(), t0=100.0):
    """A bag of image messages ``images`` (``(msgtype, fields)`` each, header added) on CAM and
    PointCloud2 ``clouds`` (fields) on LIDAR, recorded at ``t0 + 0.1 k``; a field dict may
    carry ``stamp`` (header time) apart from the record time."""
    writer, store, ser = bag_writer(path, ros, storage, compression)
    T = store.types
    with writer:
        for topic, msgs in ((CAM, images), (LIDAR, [(POINT_CLOUD2, c) for c in clouds])):
            if not msgs:
                continue
            conn = writer.add_connection(topic, msgs[0][0], typestore=store)
            for k, (msgtype, fields) in enumerate(msgs):
                t_rec = t0 + 0.1 * k
                fields = dict(fields)
                stamp = fields.pop("stamp", t_rec)
                msg = T[msgtype](header=header(store, ros, stamp), **fields)
                writer.write(conn, int(round(t_rec * 1e9)), ser(msg, msgtype))
    return path


IMAGE, COMPRESSED = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"


def jpeg_frame(fmt="jpeg", **extra):
    data = cv2.imencode(".jpg", RGB[:, :, ::-1])[1].reshape(-1)
    return COMPRESSED, {"format": fmt, "data": data, **extra}


@pytest.mark.parametrize(
    "ros, storage, compression",
    [(1, None, "bz2"), (1, None, "lz4")]
    + [(2, s, c) for s in ("sqlite3", "mcap") for c in ("file", "message")],
)
def test_compressed_bags(tmp_path, ros, storage, compression):
    frames = [jpeg_frame() for _ in range(3)]
    path = tmp_path / ("b.bag" if ros == 1 else "b")
    bag = write_bag(path, ros, storage or "sqlite3", compression, images=frames)
    seq = Sequence.open(import_rosbag([bag], tmp_path / "ds", CAM, name="s"))
    assert np.allclose(seq.t_sec, [100.0, 100.1, 100.2])
    assert seq.image_path(2).read_bytes() == frames[2][1]["data"].tobytes()


def raw_frame(encoding, pixels, pad=3, big_endian=False):
    """An Image message of ``pixels`` ``[H, W, C]`` (any dtype), each row padded by ``pad``
    bytes as some drivers align rows."""
    row = pixels.reshape(H, -1).view(np.uint8).reshape(H, -1)
    data = np.zeros((H, row.shape[1] + pad), np.uint8)
    data[:, : row.shape[1]] = row
    fields = {"height": H, "width": W, "encoding": encoding, "is_bigendian": big_endian}
    return IMAGE, {**fields, "step": data.shape[1], "data": data.reshape(-1)}


ALPHA = np.full((H, W, 1), 255, np.uint8)
GREY16 = (RGB[:, :, :1].astype(np.uint16) << 8) | 0x5A


@pytest.mark.parametrize(
    "encoding, pixels, big_endian, want",
    [
        ("rgba8", np.concatenate([RGB, ALPHA], axis=2), False, RGB),
        ("bgra8", np.concatenate([RGB[:, :, ::-1], ALPHA], axis=2), False, RGB),
        ("8UC3", np.ascontiguousarray(RGB[:, :, ::-1]), False, RGB),
        ("mono8", RGB[:, :, :1].copy(), False, np.repeat(RGB[:, :, :1], 3, axis=2)),
        ("mono16", GREY16, False, np.repeat(RGB[:, :, :1], 3, axis=2)),
        ("mono16", GREY16.byteswap(), True, np.repeat(RGB[:, :, :1], 3, axis=2)),
    ],
)
def test_raw_encodings_with_padded_rows(tmp_path, encoding, pixels, big_endian, want):
    frame = raw_frame(encoding, pixels, big_endian=big_endian)
    bag = write_bag(tmp_path / "b", images=[frame])
    seq = Sequence.open(import_rosbag([bag], tmp_path / "ds", CAM, name="s"))
    assert np.array_equal(seq.load_image(0), want)


def test_yuv422_both_byte_orders(tmp_path):
    # mid-grey: Y = 128, U = V = 128 in either byte order
    uyvy = np.full((H, W, 2), 128, np.uint8)
    for k, encoding in enumerate(("yuv422", "yuv422_yuy2")):
        bag = write_bag(tmp_path / f"b{k}", images=[raw_frame(encoding, uyvy)])
        seq = Sequence.open(import_rosbag([bag], tmp_path / "ds", CAM, name=f"s{k}"))
        assert np.abs(seq.load_image(0).astype(int) - 128).max() <= 2


@pytest.mark.parametrize(
    "fmt", ["jpeg", "png", "bgr8; jpeg compressed bgr8", "rgb8; compressed bgr8", ""]
)
def test_compressed_format_strings_as_drivers_write_them(tmp_path, fmt):
    ext = ".png" if "png" in fmt else ".jpg"
    data = cv2.imencode(ext, RGB[:, :, ::-1])[1].reshape(-1)
    bag = write_bag(tmp_path / "b", images=[(COMPRESSED, {"format": fmt, "data": data})])
    seq = Sequence.open(import_rosbag([bag], tmp_path / "ds", CAM, name="s"))
    assert seq.image_path(0).suffix == ext and seq.image_path(0).read_bytes() == data.tobytes()


def test_zero_stamps_take_the_record_time(tmp_path, caplog):
    bag = write_bag(tmp_path / "b", images=[jpeg_frame(stamp=0.0) for _ in range(3)])
    seq = Sequence.open(import_rosbag([bag], tmp_path / "ds", CAM, name="s"))
    assert np.allclose(seq.t_sec, [100.0, 100.1, 100.2])
    assert "3 of 3 frames have a zero header stamp" in caplog.text


def test_repeated_and_reordered_stamps_are_skipped(tmp_path, caplog):
    stamps = [1.0, 1.0, 2.0, 1.5, 3.0]
    bag = write_bag(tmp_path / "b", images=[jpeg_frame(stamp=t) for t in stamps])
    seq = Sequence.open(import_rosbag([bag], tmp_path / "ds", CAM, name="s"))
    assert np.allclose(seq.t_sec, [1.0, 2.0, 3.0]) and len(seq) == 3
    assert "2 frames skipped" in caplog.text and "first: message 1" in caplog.text


# --------------------------------------------------------------------------- PointCloud2

F4, F8, U1, U2, U4 = 7, 8, 2, 4, 6  # sensor_msgs/PointField datatypes
_NP = {F4: "f4", F8: "f8", U1: "u1", U2: "u2", U4: "u4"}
DRIVERS = {
    # name: ([(field, offset, datatype)], point_step)
    "velodyne": ([("x", 0, F4), ("y", 4, F4), ("z", 8, F4), ("intensity", 12, F4),
                  ("ring", 16, U2), ("time", 18, F4)], 22),
    "ouster": ([("x", 0, F4), ("y", 4, F4), ("z", 8, F4), ("intensity", 16, F4), ("t", 20, U4),
                ("reflectivity", 24, U2), ("ring", 26, U2), ("ambient", 28, U2),
                ("range", 32, U4)], 48),
    "hesai": ([("x", 0, F4), ("y", 4, F4), ("z", 8, F4), ("intensity", 12, F4),
               ("timestamp", 16, F8), ("ring", 24, U2)], 32),
    "livox": ([("x", 0, F4), ("y", 4, F4), ("z", 8, F4), ("reflectivity", 12, U1),
               ("tag", 13, U1), ("line", 14, U1), ("timestamp", 16, F8)], 24),
}  # fmt: skip


def cloud_fields(store, driver, xyz, intensity, height=1, big_endian=False):
    """PointCloud2 fields of ``xyz`` ``[N, 3]`` in ``driver``'s layout (row_step padded)."""
    layout, step = DRIVERS[driver]
    order = ">" if big_endian else "<"
    dtype = np.dtype(
        {
            "names": [n for n, _, _ in layout],
            "formats": [order + _NP[d] for _, _, d in layout],
            "offsets": [o for _, o, _ in layout],
            "itemsize": step,
        }
    )
    points = np.zeros(len(xyz), dtype)
    for k, n in enumerate("xyz"):
        points[n] = xyz[:, k]
    points[layout[3][0]] = intensity
    width = len(xyz) // height
    rows = np.zeros((height, width * step + 8), np.uint8)  # 8 bytes of row padding
    rows[:, : width * step] = points.view(np.uint8).reshape(height, -1)
    PF = store.types["sensor_msgs/msg/PointField"]
    return {
        "height": height,
        "width": width,
        "fields": [PF(name=n, offset=o, datatype=d, count=1) for n, o, d in layout],
        "is_bigendian": big_endian,
        "point_step": step,
        "row_step": rows.shape[1],
        "data": rows.reshape(-1),
        "is_dense": False,
    }


@pytest.mark.parametrize("driver", sorted(DRIVERS))
@pytest.mark.parametrize("organized, big_endian", [(False, False), (True, False), (False, True)])
def test_driver_point_clouds(tmp_path, driver, organized, big_endian):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    xyz = np.random.default_rng(2).uniform(-30, 30, (64, 3)).astype(np.float32)
    if organized:
        xyz[::4] = np.nan  # no return
    fields = cloud_fields(store, driver, xyz, 200, 4 if organized else 1, big_endian)
    bag = write_bag(tmp_path / "b", images=[jpeg_frame()], clouds=[fields])
    seq_dir = import_rosbag([bag], tmp_path / "ds", CAM, lidar_topic=LIDAR, name="s")
    scan = ScanFolder.open(seq_dir / SCAN_DIR).load(0)
    keep = np.isfinite(xyz).all(axis=1)
    assert np.array_equal(scan[:, :3], xyz[keep]) and (scan[:, 3] == 200).all()


# --------------------------------------------------------------------------- tf poses


def write_tf_bag(path, poses, ros=2):
    """JPEG frames on CAM at 100.0, 100.1, ... and ``/tf`` with ``map -> base`` (``poses``
    ``[N, 4, 4]`` at the frame times) beside ``base -> camera`` (a fixed mount)."""
    from scipy.spatial.transform import Rotation

    writer, store, ser = bag_writer(path, ros)
    T = store.types

    def stamped(t, parent, child, pose):
        x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
        transform = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        )
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(store, ros, t, parent), child_frame_id=child, transform=transform
        )

    with writer:
        cam = writer.add_connection(CAM, COMPRESSED, typestore=store)
        tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=store)
        for k, pose in enumerate(poses):
            t = 100.0 + 0.1 * k
            _, fields = jpeg_frame()
            writer.write(
                cam,
                int(t * 1e9),
                ser(T[COMPRESSED](header=header(store, ros, t), **fields), COMPRESSED),
            )
            msg = T["tf2_msgs/msg/TFMessage"](
                transforms=[
                    stamped(t, "map", "base", pose),
                    stamped(t, "base", "camera", np.eye(4)),
                ]
            )
            writer.write(tf, int(t * 1e9), ser(msg, tf.msgtype))
    return path


def test_tf_child_frame_gives_the_poses(tmp_path):
    from helpers import toy_trajectory

    from i3dslam.errors import DataError

    truth = toy_trajectory(4).T_world_cam
    bag = write_tf_bag(tmp_path / "tf", truth)
    seq_dir = import_rosbag([bag], tmp_path / "ds", CAM, pose_topic="/tf", tf_frame="base")
    assert np.allclose(Sequence.open(seq_dir).poses_gt.T_world_cam, truth, atol=1e-9)
    for frame in (None, "odom"):
        with pytest.raises(DataError, match=r"tf: /tf is tf2_msgs/msg/TFMessage: .*--tf-frame "
                           r"\(transforms seen: base->camera, map->base\)"):  # fmt: skip
            import_rosbag([bag], tmp_path / "ds", CAM, pose_topic="/tf", tf_frame=frame, name="x")


def test_lidar_zero_and_repeated_stamps(tmp_path, caplog):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    xyz = np.random.default_rng(3).uniform(-30, 30, (8, 3)).astype(np.float32)
    clouds = [cloud_fields(store, "velodyne", xyz + k, 1) for k in range(4)]
    clouds[0]["stamp"] = 0.0  # -> record time 100.0
    clouds[2]["stamp"] = 100.1  # repeats scan 1's stamp
    bag = write_bag(tmp_path / "b", images=[jpeg_frame()], clouds=clouds)
    seq_dir = import_rosbag([bag], tmp_path / "ds", CAM, lidar_topic=LIDAR, name="s")
    folder = ScanFolder.open(seq_dir / SCAN_DIR)
    assert np.allclose(folder.t_sec, [100.0, 100.1, 100.3])
    assert np.array_equal(folder.load(2)[:, :3], xyz + 3)
    assert "1 scans skipped" in caplog.text
