"""ROS 1 / ROS 2 bags in: an equirect image topic (+ LiDAR, + poses) -> one dataset sequence.

::

    bag(s) --AnyReader--> image topic   -> images/NNNNNN.{png,jpg} + timestamps.txt
                          pose topic    -> poses_gt.tum (interpolated at the frame times)
                          lidar topic   -> scans/ (``i3dslam.io.scans``)

``CompressedImage`` payloads are written byte for byte (no second lossy encoding);
``Image`` messages (``messages.RAW_ENCODINGS``) become PNG. Every time is the message
header's stamp (the bag's record time where a driver leaves it zero); image messages whose
time does not increase are skipped with a warning. A pose topic gives ground truth only
where it covers every frame; otherwise its poses go to ``poses_recorded.tum`` and the
sequence has no ground truth.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..errors import DataError
from ..geometry import Trajectory, write_tum
from ..progress import NoProgress, Progress
from . import messages as m
from .bag_sinks import FrameSink, PoseSink
from .scans import SCAN_DIR, ScanWriter
from .target import new_sequence, sequence_meta

log = logging.getLogger(__name__)

IMAGE_TYPES = (m.IMAGE, m.COMPRESSED_IMAGE)


@contextmanager
def open_bags(bags: list[Path]):
    """An open ``rosbags.highlevel.AnyReader``; unreadable bags -> ``DataError`` naming them."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    for bag in bags:
        if not bag.exists():
            raise DataError(f"{bag}: bag not found")
    reader = AnyReader(bags)
    try:
        reader.open()
    except (AnyReaderError, *_reader_errors()) as exc:
        raise DataError(f"{_names(bags)}: not a readable ROS bag ({exc})") from None
    try:
        yield reader
    finally:
        reader.close()


def decode(reader, raw: bytes, conn, source: str):
    """The message ``raw`` of connection ``conn``; a payload that is not of the connection's
    type (a cut or corrupted record) -> ``DataError`` naming ``source``, topic and type."""
    from rosbags.highlevel import AnyReaderError

    try:
        return reader.deserialize(raw, conn.msgtype)
    except AnyReaderError as exc:
        raise DataError(
            f"{source}: {conn.topic}: a message is not a valid {conn.msgtype} ({exc})"
        ) from None


def _reader_errors() -> tuple[type[Exception], ...]:
    """What rosbags' readers raise on a cut or corrupt bag (sqlite3 storage: apsw's errors
    once the open succeeded but a page is missing)."""
    import apsw
    from rosbags.rosbag1 import ReaderError as Ros1Error
    from rosbags.rosbag2 import ReaderError as Ros2Error

    return Ros1Error, Ros2Error, apsw.Error, EOFError, OSError


def _names(bags: list[Path]) -> str:
    return ", ".join(str(b) for b in bags)


def topic_connections(reader, bags: list[Path], topic: str, allowed: tuple[str, ...]) -> list:
    """The connections of ``topic``; a missing topic or wrong type lists what the bag has."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        listing = ", ".join(f"{t} ({info.msgtype})" for t, info in sorted(reader.topics.items()))
        raise DataError(f"{_names(bags)}: no topic '{topic}'; the bag has: {listing or 'none'}")
    if conns[0].msgtype not in allowed:
        raise DataError(
            f"{_names(bags)}: topic '{topic}' is {conns[0].msgtype}, expected "
            f"{' or '.join(allowed)}"
        )
    return conns


def interpolate_poses(t_ref: np.ndarray, T_ref: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Poses ``[M, 4, 4]`` at ``t_query`` ``[M]`` (inside ``t_ref``'s span): linear in
    position, slerp in rotation; a query time equal to a reference time copies its pose."""
    idx = np.clip(np.searchsorted(t_ref, t_query), 0, len(t_ref) - 1)
    exact = np.abs(t_ref[idx] - t_query) < 1e-9
    out = T_ref[idx].copy()
    todo = np.flatnonzero(~exact)
    if len(todo):
        rots = Slerp(t_ref, Rotation.from_matrix(T_ref[:, :3, :3]))(t_query[todo])
        out[todo, :3, :3] = rots.as_matrix()
        for k in range(3):
            out[todo, k, 3] = np.interp(t_query[todo], t_ref, T_ref[:, k, 3])
    return out


def _messages(
    reader, conns: list, start_sec: float | None, duration_sec: float | None
) -> Iterator[tuple[object, int, bytes]]:
    start_ns = reader.start_time + (0 if start_sec is None else int(start_sec * 1e9))
    stop_ns = None if duration_sec is None else start_ns + int(duration_sec * 1e9)
    yield from reader.messages(connections=conns, start=start_ns, stop=stop_ns)


def import_rosbag(
    bags: list[Path],
    out_dir: Path,
    image_topic: str,
    lidar_topic: str | None = None,
    pose_topic: str | None = None,
    start_sec: float | None = None,
    duration_sec: float | None = None,
    name: str | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
    tf_frame: str | None = None,
) -> Path:
    """Import one traversal from ``bags`` into dataset ``out_dir`` -> the sequence folder.

    ``start_sec`` counts from the bag's first message; ``duration_sec`` bounds the window.
    A ``pose_topic`` of ``tf2_msgs/TFMessage`` (``/tf``) needs ``tf_frame``, the child frame
    whose transforms are the poses. The sequence joins the dataset's eval split
    (``splits.yaml`` is created if needed).
    """
    bags = [Path(b) for b in bags]
    name = name or bags[0].stem
    source = _names(bags)
    with open_bags(bags) as reader, new_sequence(out_dir, name, overwrite) as writer:
        roles = {image_topic: IMAGE_TYPES, lidar_topic: (m.POINT_CLOUD2,), pose_topic: m.POSE_TYPES}
        conns = [
            c
            for topic, allowed in roles.items()
            if topic is not None
            for c in topic_connections(reader, bags, topic, allowed)
        ]
        frames = FrameSink(writer, source)
        scans = ScanWriter(writer.root / SCAN_DIR) if lidar_topic else None
        poses = PoseSink(pose_topic, tf_frame)
        n_scans_skipped = 0
        pose_type = next((c.msgtype for c in conns if c.topic == pose_topic), None)
        advance = (progress or NoProgress()).task(f"import {name}", sum(c.msgcount for c in conns))
        try:
            for conn, record_ns, raw in _messages(reader, conns, start_sec, duration_sec):
                msg = decode(reader, raw, conn, source)
                if conn.topic == image_topic:
                    frames.add(msg, conn.msgtype, record_ns)
                elif conn.topic == lidar_topic:
                    t_scan = m.message_time_sec(msg.header, record_ns)[0]
                    if scans.t_sec and t_scan <= scans.t_sec[-1]:
                        n_scans_skipped += 1  # a repeated or reordered scan
                    else:
                        scans.write(t_scan, m.pointcloud2_to_xyzi(msg))
                else:
                    poses.add(msg, conn.msgtype, record_ns)
                advance(1)
        except m.MessageError as exc:
            raise DataError(f"{source}: {conn.topic}: {exc}") from None
        except _reader_errors() as exc:
            raise DataError(f"{source}: bag is truncated or corrupt ({exc})") from None
        if not frames.t_sec:
            raise DataError(f"{source}: no '{image_topic}' messages in the chosen time window")
        poses.check(source, pose_type)
        frames.report(image_topic)
        t_sec = np.asarray(frames.t_sec)
        bag_names = ", ".join(b.name for b in bags)
        writer.meta = sequence_meta(
            f"rosbag:{bag_names}",
            *frames.size,
            t_sec,
            {"image_topic": image_topic, "lidar_topic": lidar_topic, "pose_topic": pose_topic},
        )
        poses_gt = _ground_truth(writer.root, pose_topic, poses.t_sec, poses.T, t_sec)
        if scans is not None:
            scans.finish()
        if n_scans_skipped:
            log.warning("%s: %d scans skipped: time not increasing", lidar_topic, n_scans_skipped)
        writer.finish(poses_gt, t_sec)
    log.info("imported %d frames of %s into %s", len(t_sec), source, writer.root)
    return writer.root


def _ground_truth(seq_dir: Path, topic, pose_t, pose_T, t_sec) -> Trajectory | None:
    if not pose_t:
        if topic is not None:
            log.warning("%s: no pose messages in the window: no ground truth", topic)
        return None
    order = np.argsort(pose_t, kind="stable")
    t_ref, T_ref = np.asarray(pose_t)[order], np.asarray(pose_T)[order]
    keep = np.concatenate([[True], np.diff(t_ref) > 0])
    t_ref, T_ref = t_ref[keep], T_ref[keep]
    if t_sec[0] < t_ref[0] - 1e-9 or t_sec[-1] > t_ref[-1] + 1e-9:
        path = write_tum(seq_dir / "poses_recorded.tum", Trajectory(t_ref, T_ref))
        log.warning(
            "%s covers %.3f..%.3f s, frames %.3f..%.3f s: no ground truth; poses kept in %s",
            topic,
            t_ref[0],
            t_ref[-1],
            t_sec[0],
            t_sec[-1],
            path,
        )
        return None
    return Trajectory(t_sec, interpolate_poses(t_ref, T_ref, t_sec))


def bag_scans(bags: list[Path], lidar_topic: str) -> tuple[int, Iterator[tuple[float, np.ndarray]]]:
    """The number of ``lidar_topic`` messages and an iterator of ``(t_sec, [N, 4] x y z
    intensity)`` scans in time order (header stamps), read one at a time."""
    bags = [Path(b) for b in bags]
    with open_bags(bags) as reader:
        n = sum(c.msgcount for c in topic_connections(reader, bags, lidar_topic, (m.POINT_CLOUD2,)))

    def scans() -> Iterator[tuple[float, np.ndarray]]:
        with open_bags(bags) as reader:
            conns = topic_connections(reader, bags, lidar_topic, (m.POINT_CLOUD2,))
            try:
                for conn, record_ns, raw in reader.messages(connections=conns):
                    msg = decode(reader, raw, conn, _names(bags))
                    t_sec = m.message_time_sec(msg.header, record_ns)[0]
                    yield t_sec, m.pointcloud2_to_xyzi(msg)
            except m.MessageError as exc:
                raise DataError(f"{_names(bags)}: {lidar_topic}: {exc}") from None
            except _reader_errors() as exc:
                raise DataError(f"{_names(bags)}: bag is truncated or corrupt ({exc})") from None

    return n, scans()
