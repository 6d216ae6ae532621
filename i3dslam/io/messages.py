"""ROS message <-> array conversions shared by the bag importer and exporter.

Message objects are the ``rosbags`` typestore dataclasses (ROS 1 and ROS 2 alike: both
stores name types ``pkg/msg/Type``). Times are float seconds; stamps ``(sec, nanosec)``.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_TYPES = (POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY, TF_MESSAGE)

# ROS Bayer names the top-left 2x2 tile; OpenCV names the second row's (as in cv_bridge)
_BAYER_TO_RGB = {
    "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
}
# encoding -> (bytes per pixel, OpenCV conversion to RGB or None for rgb8 itself); the
# untyped OpenCV names mean what cv_bridge makes of them (8UC3 = bgr8, 8UC1 = mono8)
_RAW_TO_RGB = {
    "rgb8": (3, None),
    "bgr8": (3, cv2.COLOR_BGR2RGB),
    "8uc3": (3, cv2.COLOR_BGR2RGB),
    "rgba8": (4, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, cv2.COLOR_BGRA2RGB),
    "8uc4": (4, cv2.COLOR_BGRA2RGB),
    "mono8": (1, cv2.COLOR_GRAY2RGB),
    "8uc1": (1, cv2.COLOR_GRAY2RGB),
    "mono16": (2, cv2.COLOR_GRAY2RGB),  # the high byte kept
    "yuv422": (2, cv2.COLOR_YUV2RGB_UYVY),  # ROS's yuv422 is UYVY
    "uyvy": (2, cv2.COLOR_YUV2RGB_UYVY),
    "yuv422_yuy2": (2, cv2.COLOR_YUV2RGB_YUYV),
    "yuyv": (2, cv2.COLOR_YUV2RGB_YUYV),
    **{name: (1, code) for name, code in _BAYER_TO_RGB.items()},
}
RAW_ENCODINGS = tuple(_RAW_TO_RGB)
_REFUSED = {
    "16uc1": "a 16-bit single-channel image (depth or thermal), not a camera's grey image; "
    "publish it as mono16 if it is one",
    "32fc1": "a float depth image, not a camera image",
}
# PointField datatype codes -> numpy types
_FIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


class MessageError(ValueError):
    """A message this module cannot convert; the caller adds the file and topic."""


def stamp_sec(header) -> float:
    stamp = header.stamp
    return stamp.sec + 1e-9 * (stamp.nanosec if hasattr(stamp, "nanosec") else stamp.nsec)


def message_time_sec(header, record_ns: int) -> tuple[float, bool]:
    """The header stamp in seconds, or the bag's record time when the stamp is zero (a
    driver that never sets it) -> ``(t_sec, True when the record time was used)``."""
    t_sec = stamp_sec(header)
    return (record_ns * 1e-9, True) if t_sec == 0.0 else (t_sec, False)


def stamp_ns(t_sec: float) -> int:
    return int(round(t_sec * 1e9))


# --------------------------------------------------------------------------- images


def raw_image_to_rgb(msg) -> np.ndarray:
    """``sensor_msgs/Image`` -> ``[H, W, 3]`` uint8 RGB (``RAW_ENCODINGS``: rgb8, bgr8, rgba8,
    bgra8, mono8, mono16, yuv422, bayer_*8, and the 8UC* names); row padding in ``step`` is
    skipped. 16UC1 and 32FC1 (depth) are refused with the reason."""
    enc = msg.encoding.lower()
    if enc in _REFUSED:
        raise MessageError(f"image encoding '{msg.encoding}' is {_REFUSED[enc]}")
    if enc not in _RAW_TO_RGB:
        raise MessageError(
            f"image encoding '{msg.encoding}' is not supported "
            f"(supported: {', '.join(RAW_ENCODINGS)})"
        )
    pixel_bytes, code = _RAW_TO_RGB[enc]
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if msg.step < msg.width * pixel_bytes or len(data) < msg.step * msg.height:
        raise MessageError(
            f"image data holds {len(data)} bytes, too few for "
            f"{msg.width}x{msg.height} {enc} (step {msg.step})"
        )
    rows = data[: msg.step * msg.height].reshape(msg.height, msg.step)
    pixels = np.ascontiguousarray(rows[:, : msg.width * pixel_bytes])
    if enc == "mono16":
        pixels = pixels.view(">u2" if msg.is_bigendian else "<u2") >> 8
        pixels = pixels.astype(np.uint8)
    elif pixel_bytes > 1:
        pixels = pixels.reshape(msg.height, msg.width, pixel_bytes)
    return pixels if code is None else cv2.cvtColor(pixels, code)


def encoded_suffix(data: bytes) -> str | None:
    """``.png`` / ``.jpg`` from the payload's magic bytes (the ``format`` string varies)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return ".png"
    if data[:3] == b"\xff\xd8\xff":
        return ".jpg"
    return None


def decode_rgb(data: bytes) -> np.ndarray:
    """PNG / JPEG bytes -> ``[H, W, 3]`` uint8 RGB."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise MessageError("compressed image does not decode (corrupt or truncated)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encoded_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` of PNG / JPEG bytes from their header, without decoding pixels."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return struct.unpack(">II", data[16:24])
    pos = 2
    while pos + 9 < len(data):
        if data[pos] != 0xFF:
            pos += 1
            continue
        marker = data[pos + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            pos += 1 if marker == 0xFF else 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame
            height, width = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return width, height
        pos += 2 + struct.unpack(">H", data[pos + 2 : pos + 4])[0]
    raise MessageError("JPEG without a frame header (truncated?)")


# --------------------------------------------------------------------------- poses


def pose_msg_to_T(msg, msgtype: str) -> np.ndarray:
    """PoseStamped / PoseWithCovarianceStamped / Odometry -> ``T_frame_child`` ``[4, 4]``."""
    pose = msg.pose if msgtype == POSE_STAMPED else msg.pose.pose
    q = pose.orientation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return T


def transform_to_T(transform) -> np.ndarray:
    """``geometry_msgs/Transform`` -> ``T_parent_child`` ``[4, 4]``."""
    q, t = transform.rotation, transform.translation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [t.x, t.y, t.z]
    return T


# --------------------------------------------------------------------------- point clouds


def pointcloud2_to_xyzi(msg) -> np.ndarray:
    """``sensor_msgs/PointCloud2`` -> ``[N, 4]`` float32 x, y, z, intensity (``reflectivity``
    when there is no ``intensity``, NaN when neither); fields of any type and offset, padding
    in ``point_step`` and ``row_step``, either endianness, organized clouds (height > 1);
    points with a non-finite coordinate (an organized cloud's no-return) are dropped."""
    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= fields.keys():
        raise MessageError(f"PointCloud2 without x, y, z fields (has {', '.join(fields)})")
    # intensity: Velodyne, Ouster, Hesai name it so; Livox-like drivers "reflectivity"
    names = ["x", "y", "z"] + [n for n in ("intensity", "reflectivity") if n in fields][:1]
    for n in names:
        if fields[n].datatype not in _FIELD_DTYPES:
            raise MessageError(f"PointCloud2 field '{n}' has unknown datatype {fields[n].datatype}")
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": names,
            "formats": [order + _FIELD_DTYPES[fields[n].datatype] for n in names],
            "offsets": [fields[n].offset for n in names],
            "itemsize": msg.point_step,
        }
    )
    n_points = msg.width * msg.height
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if msg.row_step * msg.height > len(data) or msg.point_step * msg.width > msg.row_step:
        raise MessageError(
            f"PointCloud2 data holds {len(data)} bytes, too few for {n_points} points"
        )
    rows = data[: msg.row_step * msg.height].reshape(msg.height, msg.row_step)
    packed = np.ascontiguousarray(rows[:, : msg.point_step * msg.width]).reshape(-1)
    cloud = packed.view(dtype)
    out = np.full((n_points, 4), np.nan, dtype=np.float32)
    for k, n in enumerate(names):
        out[:, k] = cloud[n]
    return out[np.isfinite(out[:, :3]).all(axis=1)]


XYZI_FIELDS = (("x", 0), ("y", 4), ("z", 8), ("intensity", 12))
XYZI_POINT_STEP = 16
