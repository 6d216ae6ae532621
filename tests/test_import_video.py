"""360-degree video in: MP4 files written with PyAV itself.

The commands (`import video`) run through
``i3dslam/cli/importers.py``.
"""

import numpy as np
import pytest
import video_writer
from typer.testing import CliRunner
from video_writer import flat_frames

from i3dslam.cli import app
from i3dslam.dataset import Sequence
from i3dslam.errors import DataError
from i3dslam.io.video import import_video

runner = CliRunner(env={"COLUMNS": "200"})
W, H = 64, 32


def write_video(path, n_frames=6, width=W, height=H, rate=10, fmt=None):
    """Frames of flat colour ``40 * k`` (k = frame index), H.264."""
    frames = flat_frames(n_frames, width, height)
    return video_writer.write_video(path, frames=frames, rate=rate, fmt=fmt)


def test_mp4_frames_and_container_times(tmp_path):
    video = write_video(tmp_path / "walk.mp4")
    seq = Sequence.open(import_video(video, tmp_path / "ds"))
    assert seq.name == "walk" and len(seq) == 6 and seq.poses_gt is None
    assert np.allclose(seq.t_sec, np.arange(6) / 10.0)
    assert seq.meta.camera.rate_hz == pytest.approx(10.0)
    for k in range(6):
        assert abs(float(seq.load_image(k).mean()) - 40 * k) < 4
    every = Sequence.open(import_video(video, tmp_path / "ds", name="every2", every=2))
    assert np.allclose(every.t_sec, [0.0, 0.2, 0.4])
    assert abs(float(every.load_image(1).mean()) - 80) < 4


def test_timestamps_file_replaces_container_times(tmp_path):
    video = write_video(tmp_path / "raw.h264", n_frames=4, fmt="h264")
    with pytest.raises(DataError, match=r"raw.h264: frame 0 has no timestamp in the container"):
        import_video(video, tmp_path / "ds")
    times = tmp_path / "t.txt"
    times.write_text("".join(f"{1.7e9 + 0.5 * k:.6f}\n" for k in range(4)))
    seq = Sequence.open(import_video(video, tmp_path / "ds", timestamps=times))
    assert np.allclose(seq.t_sec - 1.7e9, [0.0, 0.5, 1.0, 1.5], atol=1e-5)
    times.write_text("0\n1\n2\n")
    with pytest.raises(DataError, match=r"t.txt: 3 timestamps, but .*raw.h264 has more frames"):
        import_video(video, tmp_path / "ds", name="other", timestamps=times)
    assert not (tmp_path / "ds" / "sequences" / "other").exists()


def test_bad_videos(tmp_path):
    square = write_video(tmp_path / "square.mp4", width=32, height=32)
    with pytest.raises(DataError, match=r"square.mp4: frames are 32x32, not a 2:1"):
        import_video(square, tmp_path / "ds")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 1000)
    with pytest.raises(DataError, match=r"junk.mp4: not a readable video"):
        import_video(junk, tmp_path / "ds")


def test_cli_import_video(tmp_path):
    video = write_video(tmp_path / "v.mp4")
    out = tmp_path / "ds"
    result = runner.invoke(
        app, ["import", "video", str(video), "--every", "3", "--out", str(out), "--name", "walk"]
    )
    assert result.exit_code == 0, result.output
    assert "2 frames 64x32" in result.output and "without ground truth" in result.output
    result = runner.invoke(
        app, ["import", "video", str(video), "--out", str(out), "--name", "walk"]
    )
    assert result.exit_code == 1 and "sequence exists already" in result.output
