"""360-degree video in: every N-th frame of an equirect MP4 -> one dataset sequence.

::

    VIDEO.mp4 --PyAV--> images/NNNNNN.png + timestamps.txt (container presentation times,
                        or the lines of a --timestamps file, one per video frame)

Frames are decoded to RGB and stored losslessly (the video itself is the lossy step).
Input that is not 2:1 (a cropped export) or is two fisheye circles side by side (an unstitched
dual-fisheye recording) is rejected.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..dataset import read_timestamps
from ..errors import DataError
from ..progress import NoProgress, Progress
from .target import check_equirect, check_not_dual_fisheye, new_sequence, sequence_meta

log = logging.getLogger(__name__)


def import_video(
    video: Path,
    out_dir: Path,
    name: str | None = None,
    timestamps: Path | None = None,
    every: int = 1,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> Path:
    """Import ``video`` into dataset ``out_dir`` as sequence ``name`` -> the sequence folder.

    ``timestamps`` (one float second per line, one line per video frame) replaces the
    container's times; ``every`` keeps frames ``0, N, 2N, ...``.
    """
    import av

    video = Path(video)
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if not video.is_file():
        raise DataError(f"{video}: video not found")
    t_file = None if timestamps is None else read_timestamps(Path(timestamps))
    try:
        container = av.open(str(video))
    except av.FFmpegError as exc:
        raise DataError(f"{video}: not a readable video ({exc})") from None
    with container, new_sequence(out_dir, name or video.stem, overwrite) as writer:
        if not container.streams.video:
            raise DataError(f"{video}: no video stream")
        stream = container.streams.video[0]
        width, height = stream.codec_context.width, stream.codec_context.height
        check_equirect(video, width, height)
        writer.meta = sequence_meta(f"video:{video}", width, height, np.zeros(1), {})
        t_sec, n_decoded = _decode_frames(
            video, container, stream, writer, every, timestamps, t_file, progress
        )
        times = np.asarray(t_sec)
        bad = np.flatnonzero(np.diff(times) <= 0)
        if len(bad):
            raise DataError(f"{video}: frame time {times[bad[0] + 1]:.6f} s does not increase")
        writer.meta = sequence_meta(f"video:{video.name}", width, height, times, {"every": every})
        writer.finish(None, times)
    log.info("imported %d of %d frames of %s into %s", len(times), n_decoded, video, writer.root)
    return writer.root


def _decode_frames(video, container, stream, writer, every, timestamps, t_file, progress):
    """Decode ``stream``, writing every ``every``-th frame -> (kept times, frames decoded)."""
    import av

    advance = (progress or NoProgress()).task(f"import {video.name}", stream.frames or 0)
    t_sec: list[float] = []
    n_decoded = 0
    try:
        for k, frame in enumerate(container.decode(stream)):
            n_decoded = k + 1
            advance(1)
            if k % every:
                continue
            rgb = frame.to_ndarray(format="rgb24")
            if not t_sec:
                check_not_dual_fisheye(video, rgb)
            writer.write_image(len(t_sec), rgb)
            t_sec.append(_frame_time(video, timestamps, t_file, k, frame.time))
    except av.FFmpegError as exc:
        raise DataError(f"{video}: decoding failed at frame {n_decoded} ({exc})") from None
    if t_file is not None and len(t_file) != n_decoded:
        raise DataError(
            f"{timestamps}: {len(t_file)} timestamps but {video} has {n_decoded} frames"
        )
    if not t_sec:
        raise DataError(f"{video}: no frames decoded")
    return t_sec, n_decoded


def _frame_time(
    video: Path,
    timestamps: Path | None,
    t_file: np.ndarray | None,
    k: int,
    container_time: float | None,
) -> float:
    if t_file is not None:
        if k >= len(t_file):
            raise DataError(f"{timestamps}: {len(t_file)} timestamps, but {video} has more frames")
        return float(t_file[k])
    if container_time is None:
        raise DataError(
            f"{video}: frame {k} has no timestamp in the container; pass "
            "--timestamps FILE (one time in seconds per frame)"
        )
    return float(container_time)
