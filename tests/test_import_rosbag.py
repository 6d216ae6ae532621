"""ROS bags in and out: real ROS 1 / ROS 2 bags written with rosbags' own writers.

The commands (`import rosbag` and `export rosbag`) run through
``i3dslam/cli/importers.py``.
"""

import numpy as np
import pytest
from bag_writers import bag_writer as _bag_writer
from bag_writers import header as _header
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.dataset import Dataset, Sequence
from i3dslam.errors import DataError
from i3dslam.io.rosbag import import_rosbag, interpolate_poses
from i3dslam.io.rosbag_export import IMAGE_TOPIC, LIDAR_TOPIC, POSE_TOPIC, export_rosbag
from i3dslam.io.scans import SCAN_DIR, ScanFolder, ScanWriter

runner = CliRunner(env={"COLUMNS": "200"})
W, H = 16, 8


def write_raw_image_bag(path, ros, encoding, frames, t0=100.0, odometry=None):
    """A bag of ``sensor_msgs/Image`` frames (``[H, W, C]`` uint8 each) on /cam/image_raw,
    plus ``nav_msgs/Odometry`` poses ``[(t, T)]`` on /odom."""
    writer, store, ser = _bag_writer(path, ros)
    T = store.types
    with writer:
        conn = writer.add_connection("/cam/image_raw", "sensor_msgs/msg/Image", typestore=store)
        for i, pixels in enumerate(frames):
            t = t0 + 0.1 * i
            pixels = pixels.reshape(pixels.shape[0], pixels.shape[1], -1)
            msg = T["sensor_msgs/msg/Image"](
                header=_header(store, ros, t),
                height=pixels.shape[0],
                width=pixels.shape[1],
                encoding=encoding,
                is_bigendian=0,
                step=pixels.shape[1] * pixels.shape[2],
                data=pixels.reshape(-1),
            )
            writer.write(conn, int(t * 1e9), ser(msg, conn.msgtype))
        if odometry is not None:
            conn = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
            for t, T_pose in odometry:
                writer.write(
                    conn, int(t * 1e9), ser(_odometry(store, ros, t, T_pose), conn.msgtype)
                )
    return path


def _odometry(store, ros, t, T_pose):
    from scipy.spatial.transform import Rotation

    T = store.types
    x, y, z, w = Rotation.from_matrix(T_pose[:3, :3]).as_quat()
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=T_pose[0, 3], y=T_pose[1, 3], z=T_pose[2, 3]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
    )
    cov = np.zeros(36)
    twist = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
        angular=T["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
    )
    return T["nav_msgs/msg/Odometry"](
        header=_header(store, ros, t, "map"),
        child_frame_id="base",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov),
    )


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize(
    ("ros", "storage", "suffix"), [(1, "sqlite3", ".bag"), (2, "sqlite3", ""), (2, "mcap", "")]
)
def test_sim_export_import_round_trip(tiny_campus, tmp_path, ros, storage, suffix):
    (native,) = Dataset.open(tiny_campus, load_map=False).split("eval")
    assert (native.root / "timestamps.txt").is_file()  # the simulator writes frame times
    bag = export_rosbag(native, tmp_path / f"trav{suffix}", ros=ros, storage=storage)
    seq_dir = import_rosbag(
        [bag], tmp_path / "imported", IMAGE_TOPIC, pose_topic=POSE_TOPIC, name="night"
    )
    seq = Sequence.open(seq_dir)
    assert len(seq) == len(native) and seq.meta.camera.width == native.meta.camera.width
    assert np.abs(seq.t_sec - native.t_sec).max() < 1e-6
    assert np.abs(seq.poses_gt.T_world_cam - native.poses_gt.T_world_cam).max() < 1e-9
    for i in range(len(seq)):
        assert seq.image_path(i).read_bytes() == native.image_path(i).read_bytes()
    assert seq.meta.camera.rate_hz == pytest.approx(native.meta.camera.rate_hz, rel=1e-3)


def _tiny_sequence(tmp_path, n=5, with_scans=True):
    """A 16x8 dataset sequence with ground truth and (optionally) LiDAR scans."""
    from helpers import toy_trajectory

    from i3dslam.dataset import CameraMeta, DatasetWriter, SequenceMeta

    rng = np.random.default_rng(0)
    meta = SequenceMeta(world="w", condition="c", camera=CameraMeta(width=W, height=H, rate_hz=10))
    writer = DatasetWriter(tmp_path / "ds").sequence("s", meta)
    for i in range(n):
        writer.write_image(i, rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
    writer.finish(toy_trajectory(n))
    if with_scans:
        scans = ScanWriter(writer.root / SCAN_DIR)
        for k in range(3):
            scans.write(0.15 * k, rng.normal(size=(50 + k, 4)).astype(np.float32))
        scans.finish()
    return Sequence.open(writer.root)


def test_scans_round_trip_as_pointcloud2(tmp_path):
    native = _tiny_sequence(tmp_path)
    bag = export_rosbag(native, tmp_path / "b2", ros=2)
    seq_dir = import_rosbag([bag], tmp_path / "out", IMAGE_TOPIC, lidar_topic=LIDAR_TOPIC)
    got, want = ScanFolder.open(seq_dir / SCAN_DIR), ScanFolder.open(native.root / SCAN_DIR)
    assert np.allclose(got.t_sec, want.t_sec) and len(got) == 3
    for k in range(3):
        assert np.array_equal(got.load(k), want.load(k))
    assert Sequence.open(seq_dir).poses_gt is None  # no pose topic given


def test_window_selects_frames(tmp_path):
    native = _tiny_sequence(tmp_path, n=10, with_scans=False)
    bag = export_rosbag(native, tmp_path / "b.bag", ros=1)
    seq = Sequence.open(
        import_rosbag(
            [bag],
            tmp_path / "out",
            IMAGE_TOPIC,
            pose_topic=POSE_TOPIC,
            start_sec=0.25,
            duration_sec=0.3,
        )
    )
    assert np.allclose(seq.t_sec, [0.3, 0.4, 0.5])
    assert np.allclose(seq.poses_gt.T_world_cam, native.poses_gt.T_world_cam[3:6], atol=1e-9)


# --------------------------------------------------------------------------- raw images, poses


@pytest.mark.parametrize("ros", [1, 2])
@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
def test_raw_images_become_rgb(tmp_path, ros, encoding):
    rng = np.random.default_rng(1)
    channels = 1 if encoding == "mono8" else 3
    frames = [rng.integers(0, 255, (H, W, channels), dtype=np.uint8) for _ in range(3)]
    bag = write_raw_image_bag(tmp_path / ("raw.bag" if ros == 1 else "raw"), ros, encoding, frames)
    seq = Sequence.open(import_rosbag([bag], tmp_path / "out", "/cam/image_raw"))
    assert np.allclose(seq.t_sec, [100.0, 100.1, 100.2])
    for i, pixels in enumerate(frames):
        want = {"rgb8": pixels, "bgr8": pixels[:, :, ::-1], "mono8": np.repeat(pixels, 3, axis=2)}[
            encoding
        ]
        assert np.array_equal(seq.load_image(i), want)


def test_bayer_rggb_is_demosaiced(tmp_path):
    rgb = (200, 90, 30)
    mosaic = np.zeros((H, W), np.uint8)
    mosaic[0::2, 0::2], mosaic[0::2, 1::2] = rgb[0], rgb[1]  # R G
    mosaic[1::2, 0::2], mosaic[1::2, 1::2] = rgb[1], rgb[2]  # G B
    bag = write_raw_image_bag(tmp_path / "b.bag", 1, "bayer_rggb8", [mosaic[:, :, None]])
    image = Sequence.open(import_rosbag([bag], tmp_path / "out", "/cam/image_raw")).load_image(0)
    assert np.abs(image[2:-2, 2:-2].astype(int) - rgb).max() <= 2


def test_odometry_is_interpolated_at_frame_times(tmp_path):
    from helpers import random_poses

    poses = random_poses(3, seed=4)
    odom = [(99.95, poses[0]), (100.1, poses[1]), (100.3, poses[2])]
    frames = [np.zeros((H, W, 3), np.uint8)] * 3
    bag = write_raw_image_bag(tmp_path / "b.bag", 1, "rgb8", frames, odometry=odom)
    seq = Sequence.open(
        import_rosbag([bag], tmp_path / "out", "/cam/image_raw", pose_topic="/odom")
    )
    assert np.allclose(seq.poses_gt.T_world_cam[1], poses[1], atol=1e-9)  # exact time: copied
    mid = interpolate_poses(np.array([100.1, 100.3]), poses[1:], np.array([100.2]))[0]
    assert np.allclose(seq.poses_gt.T_world_cam[2], mid, atol=1e-9)
    assert np.allclose(mid[:3, 3], poses[1:, :3, 3].mean(axis=0))
    # poses that do not cover every frame are kept aside, not passed off as ground truth
    bag = write_raw_image_bag(tmp_path / "c.bag", 1, "rgb8", frames, odometry=odom[1:])
    seq_dir = import_rosbag([bag], tmp_path / "out", "/cam/image_raw", pose_topic="/odom")
    assert Sequence.open(seq_dir).poses_gt is None
    assert (seq_dir / "poses_recorded.tum").is_file()


# --------------------------------------------------------------------------- bad input


def test_bad_bags_give_one_clear_error(tmp_path):
    frames = [np.zeros((H, W, 3), np.uint8)] * 2
    bag = write_raw_image_bag(tmp_path / "b.bag", 1, "rgb8", frames)
    with pytest.raises(
        DataError,
        match=r"b.bag: no topic '/camera'; the bag has: "
        r"/cam/image_raw \(sensor_msgs/msg/Image\)",
    ):
        import_rosbag([bag], tmp_path / "out", "/camera")
    with pytest.raises(
        DataError,
        match=r"topic '/cam/image_raw' is sensor_msgs/msg/Image, "
        r"expected geometry_msgs",
    ):
        import_rosbag([bag], tmp_path / "out", "/cam/image_raw", pose_topic="/cam/image_raw")
    depth = write_raw_image_bag(tmp_path / "d.bag", 1, "16UC1", [np.zeros((H, W, 2), np.uint8)])
    with pytest.raises(DataError, match=r"d.bag: /cam/image_raw: image encoding '16UC1' is a 16"):
        import_rosbag([depth], tmp_path / "out", "/cam/image_raw")
    odd = write_raw_image_bag(
        tmp_path / "o.bag", 1, "bayer_rggb16", [np.zeros((H, W, 2), np.uint8)]
    )
    with pytest.raises(
        DataError, match=r"o.bag: /cam/image_raw: .*'bayer_rggb16' is not supported"
    ):
        import_rosbag([odd], tmp_path / "out", "/cam/image_raw")
    square = write_raw_image_bag(tmp_path / "q.bag", 1, "rgb8", [np.zeros((H, H, 3), np.uint8)])
    with pytest.raises(DataError, match=r"q.bag: frames are 8x8, not a 2:1 equirectangular"):
        import_rosbag([square], tmp_path / "out", "/cam/image_raw")
    assert not (tmp_path / "out" / "sequences" / "q").exists()  # nothing half-written stays
    truncated = tmp_path / "t.bag"
    truncated.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    with pytest.raises(DataError, match=r"t.bag: not a readable ROS bag"):
        import_rosbag([truncated], tmp_path / "out", "/cam/image_raw")
    with pytest.raises(DataError, match=r"nope.bag: bag not found"):
        import_rosbag([tmp_path / "nope.bag"], tmp_path / "out", "/cam/image_raw")


@pytest.mark.parametrize(
    ("ros", "storage", "suffix"), [(1, "sqlite3", ".bag"), (2, "sqlite3", ""), (2, "mcap", "")]
)
@pytest.mark.parametrize("kept", [0.3, 0.9])
def test_truncated_bag_is_one_clear_error(tmp_path, ros, storage, suffix, kept):
    """A bag cut short (a recording that stopped mid-write, a partial copy) is one line naming
    it, at open or at the first missing page, and nothing is half-imported."""
    import shutil

    bag = export_rosbag(_tiny_sequence(tmp_path), tmp_path / f"b{suffix}", ros, storage)
    cut = tmp_path / f"cut{suffix}"
    if ros == 1:
        files = [(bag, cut)]
    else:
        shutil.copytree(bag, cut)
        files = [(f, cut / f.name) for f in bag.iterdir() if f.suffix in (".db3", ".mcap")]
    for source, target in files:
        target.write_bytes(source.read_bytes()[: int(source.stat().st_size * kept)])
    cut_error = rf"cut{suffix}: (not a readable ROS bag|bag is truncated or corrupt) \(.+\)$"
    with pytest.raises(DataError, match=cut_error):
        import_rosbag([cut], tmp_path / "out", IMAGE_TOPIC, name="cut")
    assert not (tmp_path / "out" / "sequences" / "cut").exists()


def test_cli_import_export_and_errors(tmp_path):
    native = _tiny_sequence(tmp_path, with_scans=False)
    bag = tmp_path / "s.bag"
    result = runner.invoke(app, ["export", "rosbag", str(tmp_path / "ds"), "s", "--out", str(bag)])
    assert result.exit_code == 0, result.output
    out = tmp_path / "imported"
    result = runner.invoke(
        app,
        [
            "import",
            "rosbag",
            str(bag),
            "--image-topic",
            IMAGE_TOPIC,
            "--pose-topic",
            POSE_TOPIC,
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "5 frames 16x8 at 10.00 Hz, with ground truth" in result.output
    assert (
        Sequence.open(out / "sequences" / "s").image_path(0).read_bytes()
        == native.image_path(0).read_bytes()
    )
    result = runner.invoke(app, ["inspect", str(out / "sequences" / "s")])
    assert result.exit_code == 0 and "rosbag:s.bag" in result.output, result.output
    result = runner.invoke(
        app, ["import", "rosbag", str(bag), "--image-topic", "/x", "--out", str(out), "--name", "t"]
    )
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert f"{bag}: no topic '/x'; the bag has: /camera/image/compressed" in result.output


def test_recording_without_ground_truth_runs_vo_and_localize(tiny_campus, tmp_path):
    """An imported traversal with no pose topic: ``vo`` and ``localize`` run, and say there
    is no truth to score against."""
    import torch

    from i3dslam.loc.map_build import build_map_database
    from i3dslam.models import get_model, save_checkpoint, tiny_model_config

    (native,) = Dataset.open(tiny_campus, load_map=False).split("eval")
    bag = export_rosbag(native, tmp_path / "night", ros=2)
    seq_dir = import_rosbag([bag], tmp_path / "rec", IMAGE_TOPIC, name="night")
    assert not (seq_dir / "poses_gt.tum").exists()
    result = runner.invoke(
        app, ["vo", str(seq_dir), "--out", str(tmp_path / "vo"), "--max-frames", "12"]
    )
    assert result.exit_code == 0, result.output
    assert len((tmp_path / "vo" / "vo.tum").read_text().splitlines()) > 0
    torch.manual_seed(0)
    config = tiny_model_config()
    model = get_model(config)
    ckpt = save_checkpoint(tmp_path / "tiny.pt", model, config)
    db = build_map_database(Dataset.open(tiny_campus), model.eval(), spacing_m=4.0)
    db_path = db.save(tmp_path / "db.npz")
    out = tmp_path / "loc"
    result = runner.invoke(
        app,
        [
            "localize",
            str(seq_dir),
            "--db",
            str(db_path),
            "--ckpt",
            str(ckpt),
            "--out",
            str(out),
            "--max-frames",
            "12",
        ],
    )
    assert result.exit_code == 0, result.output
    assert (out / "fused.tum").is_file() and not (out / "poses_gt.tum").exists()
    result = runner.invoke(app, ["eval", str(out), "--gt", str(seq_dir / "poses_gt.tum")])
    assert result.exit_code == 1 and "poses_gt.tum" in result.output


@pytest.mark.parametrize("ros", [1, 2])
def test_undecodable_message_names_the_bag_and_topic(tmp_path, ros):
    """A message whose payload is not its type's (a cut or corrupted record) is one clear error
    naming the bag, the topic and the type, and leaves no half-imported sequence."""
    path = tmp_path / ("g.bag" if ros == 1 else "g")
    writer, store, _ = _bag_writer(path, ros)
    with writer:
        conn = writer.add_connection("/cam/image_raw", "sensor_msgs/msg/Image", typestore=store)
        writer.write(conn, 100_000_000_000, b"\x01\x02\x03")
    with pytest.raises(DataError, match=r"g(.bag)?: /cam/image_raw: a message is not a valid "):
        import_rosbag([path], tmp_path / "out", "/cam/image_raw", name="g")
    assert not (tmp_path / "out" / "sequences" / "g").exists()
