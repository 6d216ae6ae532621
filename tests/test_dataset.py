import numpy as np
import pytest
from helpers import toy_trajectory

from i3dslam.dataset import CameraMeta, Dataset, DatasetWriter, RigMeta, SequenceMeta
from i3dslam.errors import DataError

W, H = 32, 16


def make_dataset(root, n_frames=4, names=("train_00_a", "eval_00_b")):
    writer = DatasetWriter(root)
    rng = np.random.default_rng(0)
    writer.write_map(rng.uniform(-5, 5, size=(100, 3)).astype(np.float32), toy_trajectory(5))
    for name in names:
        meta = SequenceMeta(
            world="campus",
            condition=name.split("_")[-1],
            camera=CameraMeta(width=W, height=H, rate_hz=10.0),
            seed=1,
        )
        seq = writer.sequence(name, meta)
        for i in range(n_frames):
            seq.write_image(i, rng.integers(0, 255, size=(H, W, 3), dtype=np.uint8))
        seq.finish(toy_trajectory(n_frames))
    writer.write_splits(
        [n for n in names if n.startswith("train")], [n for n in names if n.startswith("eval")]
    )
    return root


def test_write_read_round_trip(tmp_path):
    ds = Dataset.open(make_dataset(tmp_path / "ds"))
    assert [s.name for s in ds.split("train")] == ["train_00_a"]
    seq = ds.sequences["eval_00_b"]
    assert len(seq) == 4 and seq.meta.condition == "b"
    image = seq.load_image(2)
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    assert len(ds.map_points()) == 100
    assert np.allclose(seq.poses_gt.T_world_cam, toy_trajectory(4).T_world_cam, atol=1e-8)


def test_image_pixels_survive_round_trip(tmp_path):
    writer = DatasetWriter(tmp_path)
    meta = SequenceMeta(world="w", condition="c", camera=CameraMeta(width=W, height=H, rate_hz=1))
    seq = writer.sequence("s", meta)
    rgb = np.random.default_rng(3).integers(0, 255, size=(H, W, 3), dtype=np.uint8)
    seq.write_image(0, rgb)
    seq.finish(toy_trajectory(1))
    from i3dslam.dataset import Sequence

    assert np.array_equal(Sequence.open(tmp_path / "sequences" / "s").load_image(0), rgb)


def test_missing_image(tmp_path):
    root = make_dataset(tmp_path / "ds")
    (root / "sequences/train_00_a/images/000002.png").unlink()
    with pytest.raises(DataError, match=r"train_00_a/images/000002.png: missing image"):
        Dataset.open(root)


def test_extra_images(tmp_path):
    root = make_dataset(tmp_path / "ds")
    img = root / "sequences/train_00_a/images"
    (img / "000004.png").write_bytes((img / "000000.png").read_bytes())
    with pytest.raises(DataError, match="1 more images than frames"):
        Dataset.open(root)


def test_bad_pose_line_reports_line_number(tmp_path):
    root = make_dataset(tmp_path / "ds")
    path = root / "sequences/eval_00_b/poses_gt.tum"
    lines = path.read_text().splitlines()
    lines[2] = "0.2 1 2 3"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"poses_gt.tum:3: expected 8 numbers"):
        Dataset.open(root)


def test_empty_map(tmp_path):
    root = make_dataset(tmp_path / "ds")
    header = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 0\n"
    header += "HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 0\nDATA binary\n"
    (root / "map/map.pcd").write_text(header)
    with pytest.raises(DataError, match="map.pcd: map is empty"):
        Dataset.open(root)
    with pytest.raises(DataError, match="empty map"):
        DatasetWriter(tmp_path / "other").write_map(np.zeros((0, 3)), toy_trajectory(2))


def test_corrupt_image_and_wrong_size(tmp_path):
    root = make_dataset(tmp_path / "ds")
    (root / "sequences/train_00_a/images/000001.png").write_bytes(b"not a png")
    seq = Dataset.open(root).sequences["train_00_a"]
    with pytest.raises(DataError, match="000001.png: missing or unreadable image"):
        seq.load_image(1)
    with pytest.raises(DataError, match="out of range"):
        seq.load_image(10)


def test_bad_splits_and_meta(tmp_path):
    root = make_dataset(tmp_path / "ds")
    (root / "splits.yaml").write_text("train: [train_00_a, ghost]\neval: []\n")
    with pytest.raises(DataError, match="sequence 'ghost' not in"):
        Dataset.open(root)
    (root / "splits.yaml").write_text("train: [train_00_a]\neval: [eval_00_b]\n")
    (root / "sequences/eval_00_b/meta.yaml").write_text("world: campus\ncondition: x\n")
    with pytest.raises(DataError, match=r"meta.yaml: camera: Field required"):
        Dataset.open(root)
    with pytest.raises(DataError, match="dataset folder not found"):
        Dataset.open(tmp_path / "nowhere")


def test_rig_file_is_optional_and_validated(tmp_path):
    root = make_dataset(tmp_path / "ds")
    assert Dataset.open(root).rig.camera_height_above_lidar_m is None
    DatasetWriter(root).write_map(
        np.ones((3, 3), np.float32), toy_trajectory(5), RigMeta(camera_height_above_lidar_m=-0.2)
    )
    assert Dataset.open(root).rig.camera_height_above_lidar_m == pytest.approx(-0.2)
    (root / "map" / "rig.yaml").write_text("camera_height_above_lidar_m: high\n")
    with pytest.raises(DataError, match=r"rig.yaml: camera_height_above_lidar_m"):
        Dataset.open(root)


# --------------------------------------------------------------------------- recordings


def _seq_dir(root, name="eval_00_b"):
    return root / "sequences" / name


def test_sequence_without_ground_truth_opens(tmp_path):
    from i3dslam.dataset import Sequence

    root = make_dataset(tmp_path / "ds")
    seq_dir = _seq_dir(root)
    (seq_dir / "poses_gt.tum").unlink()
    seq = Dataset.open(root).sequences["eval_00_b"]
    assert seq.poses_gt is None and len(seq) == 4
    assert np.allclose(seq.t_sec, toy_trajectory(4).t_sec)
    with pytest.raises(DataError, match=r"eval_00_b/poses_gt.tum: evaluation needs ground truth"):
        seq.require_gt("evaluation")
    (seq_dir / "timestamps.txt").unlink()
    with pytest.raises(DataError, match=r"timestamps.txt: frame timestamps not found"):
        Sequence.open(seq_dir)


def test_old_dataset_takes_times_from_poses(tmp_path):
    root = make_dataset(tmp_path / "ds")
    (_seq_dir(root) / "timestamps.txt").unlink()
    seq = Dataset.open(root).sequences["eval_00_b"]
    assert np.array_equal(seq.t_sec, seq.poses_gt.t_sec) and len(seq) == 4


def test_times_must_agree_and_increase(tmp_path):
    root = make_dataset(tmp_path / "ds")
    times = _seq_dir(root) / "timestamps.txt"
    times.write_text("0.0\n0.1\n0.25\n0.3\n")
    with pytest.raises(DataError, match=r"poses_gt.tum: pose 2 at t=0.200000 s, but frame 2"):
        Dataset.open(root)
    times.write_text("0.0\n0.1\n0.2\n")
    with pytest.raises(DataError, match=r"poses_gt.tum: 4 poses but 3 frames"):
        Dataset.open(root)
    times.write_text("0.0\n0.1\n0.1\n0.3\n")
    with pytest.raises(DataError, match=r"timestamps.txt:3: timestamp 0.1 does not increase"):
        Dataset.open(root)


def test_jpeg_frames_beside_png(tmp_path):
    import cv2

    root = make_dataset(tmp_path / "ds")
    images = _seq_dir(root) / "images"
    rgb = np.full((H, W, 3), (200, 40, 10), np.uint8)
    jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    (images / "000001.png").unlink()
    (images / "000001.jpg").write_bytes(jpeg)
    seq = Dataset.open(root).sequences["eval_00_b"]
    assert seq.image_path(1).name == "000001.jpg" and seq.image_path(2).name == "000002.png"
    assert np.abs(seq.load_image(1).astype(int) - rgb).max() <= 8
    seq.verify_images()
    (images / "000002.jpg").write_bytes(jpeg[: len(jpeg) // 3])
    with pytest.raises(DataError, match=r"frame 2 is there as 000002.png and 000002.jpg"):
        Dataset.open(root)
    (images / "000002.png").unlink()
    with pytest.raises(DataError, match=r"000002.jpg: missing or unreadable image"):
        Dataset.open(root).sequences["eval_00_b"].verify_images()


def test_overlapping_splits_are_rejected(tmp_path):
    root = make_dataset(tmp_path / "ds")
    (root / "splits.yaml").write_text("train: [train_00_a, eval_00_b]\neval: [eval_00_b]\n")
    with pytest.raises(DataError, match=r"splits.yaml: sequence 'eval_00_b' is in both"):
        Dataset.open(root)


def test_writer_without_ground_truth(tmp_path):
    from i3dslam.dataset import Sequence

    meta = SequenceMeta(world="w", condition="c", camera=CameraMeta(width=W, height=H, rate_hz=1))
    seq_writer = DatasetWriter(tmp_path).sequence("s", meta)
    seq_writer.write_image(0, np.zeros((H, W, 3), np.uint8))
    seq_writer.write_encoded(1, (tmp_path / "sequences/s/images/000000.png").read_bytes(), ".png")
    t_sec = np.array([1.7e9 + 0.123456789, 1.7e9 + 0.223456789])
    seq_writer.finish(t_sec=t_sec)
    seq = Sequence.open(tmp_path / "sequences" / "s")
    assert seq.poses_gt is None and np.abs(seq.t_sec - t_sec).max() < 1e-6
    assert not (tmp_path / "sequences/s/poses_gt.tum").exists()
