"""Where the bag importer's messages go: image frames into the sequence, poses into lists.

Both keep what the import log reports (frames skipped, record times used, TF frames seen).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import DataError
from . import messages as m
from .target import check_equirect, check_not_dual_fisheye, sequence_meta

log = logging.getLogger(__name__)


class FrameSink:
    """Writes image messages as frames: compressed bytes as they are, raw pixels as PNG.

    A frame whose time does not increase (a duplicated or reordered message) is skipped
    and counted; a zero header stamp takes the bag's record time (counted too).
    """

    def __init__(self, writer, source: str) -> None:
        self.writer, self.source = writer, source
        self.t_sec: list[float] = []
        self.size: tuple[int, int] | None = None
        self.n_seen = self.n_record_time = 0
        self.skipped: list[int] = []

    def add(self, msg, msgtype: str, record_ns: int) -> None:
        t_sec, from_record = m.message_time_sec(msg.header, record_ns)
        self.n_record_time += from_record
        self.n_seen += 1
        if self.t_sec and t_sec <= self.t_sec[-1]:
            self.skipped.append(self.n_seen - 1)
            return
        index = len(self.t_sec)
        if msgtype == m.COMPRESSED_IMAGE:
            data = msg.data.tobytes()
            suffix = m.encoded_suffix(data)
            if suffix is None:
                raise m.MessageError(f"compressed image format '{msg.format}' is not JPEG or PNG")
            self._check_size(m.encoded_size(data))
            if not index:
                check_not_dual_fisheye(Path(self.source), m.decode_rgb(data))
            self.writer.write_encoded(index, data, suffix)
        else:
            self._check_size((msg.width, msg.height))
            rgb = m.raw_image_to_rgb(msg)
            if not index:
                check_not_dual_fisheye(Path(self.source), rgb)
            self.writer.write_image(index, rgb)
        self.t_sec.append(t_sec)

    def report(self, topic: str) -> None:
        if self.n_record_time:
            log.warning(
                "%s: %d of %d frames have a zero header stamp: the bag's record time is used",
                topic,
                self.n_record_time,
                self.n_seen,
            )
        if self.skipped:
            log.warning(
                "%s: %d frames skipped because their time does not increase (duplicated or "
                "reordered messages; first: message %d)",
                topic,
                len(self.skipped),
                self.skipped[0],
            )

    def _check_size(self, size: tuple[int, int]) -> None:
        if self.size is None:
            check_equirect(Path(self.source), *size)
            self.size = size
            self.writer.meta = sequence_meta(self.source, *size, np.zeros(1), {})
        elif size != self.size:
            raise m.MessageError(
                f"frame {len(self.t_sec)} is {size[0]}x{size[1]}, frame 0 "
                f"{self.size[0]}x{self.size[1]}"
            )


class PoseSink:
    """Pose messages as ``(t_sec, T)`` lists; a ``tf2_msgs/TFMessage`` topic gives the
    transforms whose child frame is ``tf_frame`` (parent -> child as recorded, not chained)."""

    def __init__(self, topic: str | None, tf_frame: str | None) -> None:
        self.topic, self.tf_frame = topic, None if tf_frame is None else tf_frame.strip("/")
        self.t_sec: list[float] = []
        self.T: list[np.ndarray] = []
        self.tf_pairs: set[tuple[str, str]] = set()

    def add(self, msg, msgtype: str, record_ns: int) -> None:
        if msgtype != m.TF_MESSAGE:
            self.t_sec.append(m.message_time_sec(msg.header, record_ns)[0])
            self.T.append(m.pose_msg_to_T(msg, msgtype))
            return
        for tf in msg.transforms:
            parent, child = tf.header.frame_id.strip("/"), tf.child_frame_id.strip("/")
            self.tf_pairs.add((parent, child))
            if child == self.tf_frame:
                self.t_sec.append(m.message_time_sec(tf.header, record_ns)[0])
                self.T.append(m.transform_to_T(tf.transform))

    def check(self, source: str, msgtype: str | None) -> None:
        """A TF topic needs ``tf_frame``, and that frame must have been seen."""
        if msgtype != m.TF_MESSAGE:
            return
        pairs = ", ".join(f"{a}->{b}" for a, b in sorted(self.tf_pairs)) or "none"
        if self.tf_frame is None or (self.tf_pairs and not self.t_sec):
            raise DataError(
                f"{source}: {self.topic} is {m.TF_MESSAGE}: name the pose's child frame with "
                f"--tf-frame (transforms seen: {pairs})"
            )
