"""Videos as cameras and ffmpeg write them (PyAV's encoders): H.264 and H.265 in MP4 and
Matroska, MJPEG in AVI, variable frame rate, a 1/90000 time base, odd 2:1 sizes, and an
unstitched dual-fisheye recording (refused, in a video and in a bag)."""

from fractions import Fraction

import cv2
import numpy as np
import pytest
from video_writer import write_video

from i3dslam.dataset import Sequence
from i3dslam.errors import DataError
from i3dslam.io.rosbag import import_rosbag
from i3dslam.io.video import import_video


def mean_levels(seq):
    return [float(seq.load_image(k).mean()) for k in range(len(seq))]


@pytest.mark.parametrize(
    "codec, suffix",
    [
        ("libx264", ".mkv"),
        ("libx265", ".mp4"),
        ("libx265", ".mkv"),
        ("mjpeg", ".avi"),
        ("libvpx-vp9", ".webm"),
    ],
)
def test_codecs_and_containers(tmp_path, codec, suffix):
    video = write_video(tmp_path / f"v{suffix}", codec)
    seq = Sequence.open(import_video(video, tmp_path / "ds", name="s"))
    assert np.allclose(seq.t_sec, np.arange(6) / 10.0)
    assert np.allclose(mean_levels(seq), 40 * np.arange(6), atol=4)


@pytest.mark.parametrize("codec", ["libx264", "libx265"])
def test_variable_frame_rate_keeps_each_frames_time(tmp_path, codec):
    pts_ms = [0, 100, 250, 300, 500, 520]
    video = write_video(tmp_path / "vfr.mkv", codec, pts=pts_ms, time_base=Fraction(1, 1000))
    seq = Sequence.open(import_video(video, tmp_path / "ds", name="s"))
    assert np.allclose(seq.t_sec, np.array(pts_ms) / 1000.0)
    assert np.allclose(mean_levels(seq), 40 * np.arange(6), atol=4)


def test_time_base_is_not_one_over_fps(tmp_path):
    pts = [3000 * k for k in range(6)]  # 30 fps in the 90 kHz clock of MPEG streams
    video = write_video(tmp_path / "v.mp4", rate=30, pts=pts, time_base=Fraction(1, 90000))
    seq = Sequence.open(import_video(video, tmp_path / "ds", name="s"))
    assert np.allclose(seq.t_sec, np.arange(6) / 30.0)
    assert seq.meta.camera.rate_hz == pytest.approx(30.0)


def test_odd_two_to_one_size(tmp_path):
    frames = np.full((2, 33, 66, 3), 90, np.uint8)
    video = write_video(tmp_path / "odd.mp4", frames=frames, pix="yuv444p")
    seq = Sequence.open(import_video(video, tmp_path / "ds", name="s"))
    assert (seq.meta.camera.width, seq.meta.camera.height) == (66, 33) and len(seq) == 2


def dual_fisheye(h=64):
    """A 2:1 frame of two textured image circles of radius ``h / 2`` on black."""
    w = 2 * h
    rng = np.random.default_rng(0)
    rgb = rng.integers(60, 200, (h, w, 3), dtype=np.uint8)
    rows, cols = np.mgrid[0:h, 0:w]
    inside = np.minimum(
        np.hypot(rows - h / 2, cols - w / 4), np.hypot(rows - h / 2, cols - 3 * w / 4)
    )
    rgb[inside > h / 2 - 1] = 0
    return rgb


def test_dual_fisheye_is_refused(tmp_path):
    frames = np.stack([dual_fisheye()] * 3)
    video = write_video(tmp_path / "VID_0001.mp4", frames=frames, pix="yuv444p")
    with pytest.raises(DataError, match=r"VID_0001.mp4: frames look dual-fisheye"):
        import_video(video, tmp_path / "ds", name="s")
    assert not (tmp_path / "ds" / "sequences" / "s").exists()
    # an equirect frame black beyond +-80 degrees (night sky, masked nadir) is not refused
    equirect = np.random.default_rng(1).integers(60, 200, (64, 128, 3), dtype=np.uint8)
    equirect[:3], equirect[-3:] = 0, 0
    ok = write_video(tmp_path / "night.mp4", frames=np.stack([equirect] * 2), pix="yuv444p")
    assert len(Sequence.open(import_video(ok, tmp_path / "ds", name="night"))) == 2


def test_dual_fisheye_topic_is_refused(tmp_path):
    # the Insta360 ROS driver's default: CompressedImage of the unstitched frame
    from bag_writers import bag_writer, header

    writer, store, ser = bag_writer(tmp_path / "b", 2)
    data = cv2.imencode(".jpg", dual_fisheye()[:, :, ::-1])[1].reshape(-1)
    with writer:
        conn = writer.add_connection(
            "/dual_fisheye/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=store
        )
        msg = store.types["sensor_msgs/msg/CompressedImage"](
            header=header(store, 2, 1.0), format="jpeg", data=data
        )
        writer.write(conn, 10**9, ser(msg, conn.msgtype))
    with pytest.raises(DataError, match=r"b: frames look dual-fisheye"):
        import_rosbag([tmp_path / "b"], tmp_path / "ds", "/dual_fisheye/image/compressed")
