"""Videos written with PyAV's encoders and muxers, for the importer tests."""

import av
import numpy as np


def flat_frames(n=6, width=64, height=32):
    """``[n, height, width, 3]`` uint8 frames of flat colour ``40 k`` (k = frame index)."""
    return np.stack([np.full((height, width, 3), 40 * k, np.uint8) for k in range(n)])


def write_video(
    path, codec="libx264", frames=None, rate=10, pts=None, time_base=None, pix=None, fmt=None
):
    """``frames`` ``[N, H, W, 3]`` uint8 (default ``flat_frames()``) -> ``path``; ``pts`` in
    ``time_base`` units make the frame times uneven; ``fmt="h264"`` writes a raw elementary
    stream, which carries no timestamps."""
    frames = flat_frames() if frames is None else frames
    container = av.open(str(path), "w", format=fmt)
    stream = container.add_stream(codec, rate=rate)
    stream.height, stream.width = frames.shape[1:3]
    stream.pix_fmt = pix or ("yuvj420p" if codec == "mjpeg" else "yuv420p")
    if time_base is not None:
        stream.time_base = stream.codec_context.time_base = time_base
    for k, rgb in enumerate(frames):
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        if pts is not None:
            frame.pts, frame.time_base = pts[k], time_base
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path
