import numpy as np
import pytest

from i3dslam.errors import DataError
from i3dslam.loc.config import RetrievalConfig
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.inputs import image_input, range_input
from i3dslam.loc.recall import recall, top_percent_k
from i3dslam.loc.retriever import Retriever


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def toy_db(n=200, d=16, seed=0):
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * 1.0  # keyframes every metre along x
    return MapDatabase(unit(rng.normal(size=(n, d))).astype(np.float32), T, {"model": "toy"})


def test_global_query_finds_itself_with_zero_distance():
    db = toy_db()
    res = db.query(db.desc_db[17], k=3)
    assert res.indices[0] == 17 and res.distances[0] == pytest.approx(0.0, abs=1e-3)
    assert np.all(np.diff(res.distances) >= 0) and res.margin > 0


def test_gated_query_only_returns_nearby_keyframes():
    db = toy_db()
    res = db.query(db.desc_db[17], k=5, center_xyz=np.array([100.0, 0, 0]), radius_m=10.0)
    assert len(res.indices) == 5
    assert np.all(np.abs(res.positions_xyz[:, 0] - 100.0) <= 10.0)
    empty = db.query(db.desc_db[0], k=5, center_xyz=np.array([0.0, 500.0, 0]), radius_m=5.0)
    assert len(empty.indices) == 0


def test_recall_perfect_and_chance():
    db = toy_db()
    retriever = Retriever(db, None, RetrievalConfig())  # descriptors given: no model
    perfect = recall(retriever, db.desc_db, db.positions_xyz)
    assert perfect["recall@1"] == 1.0 and perfect["recall@1%"] == 1.0
    rng = np.random.default_rng(1)
    random = recall(
        retriever, unit(rng.normal(size=(300, 16))), db.positions_xyz[rng.integers(0, 200, 300)]
    )
    assert random["recall@1"] < 0.3  # chance is ~21/200
    assert top_percent_k(200) == 2 and top_percent_k(10) == 1


def test_save_load_round_trip_and_errors(tmp_path):
    db = toy_db()
    back = MapDatabase.load(db.save(tmp_path / "db.npz"))
    assert np.array_equal(back.desc_db, db.desc_db) and back.meta["model"] == "toy"
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(DataError, match="bad.npz: not a readable map database"):
        MapDatabase.load(tmp_path / "bad.npz")
    with pytest.raises(DataError, match="not found"):
        MapDatabase.load(tmp_path / "none.npz")
    with pytest.raises(DataError, match="N > 0"):
        MapDatabase(np.zeros((0, 4), np.float32), np.zeros((0, 4, 4)))


def test_inputs():
    rgb = np.full((128, 256, 3), 255, np.uint8)
    x = image_input(rgb)
    assert x.shape == (3, 64, 64) and x.dtype == np.float32 and np.allclose(x, 1.0)
    y = range_input(np.array([[0.0, 15.0, 45.0]]))
    assert np.allclose(y, [[[0.0, 0.5, 1.0]]])


def test_non_finite_descriptors_or_poses_are_rejected(tmp_path):
    db = toy_db(n=10)
    desc, T = db.desc_db.copy(), db.T_world_key.copy()
    desc[4, 2] = np.nan
    with pytest.raises(DataError, match="1 of 10 map keyframes have non-finite descriptors"):
        MapDatabase(desc, T)
    T[7, 1, 3] = np.inf
    with pytest.raises(DataError, match="non-finite keyframe poses .first: keyframe 7"):
        MapDatabase(db.desc_db, T)
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(DataError, match="empty.npz: not a readable map database .empty file"):
        MapDatabase.load(tmp_path / "empty.npz")


def test_save_into_a_folder_leaves_no_temporary_file(tmp_path):
    (tmp_path / "db.npz").mkdir()
    with pytest.raises(OSError):
        toy_db(n=5).save(tmp_path / "db.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db.npz"]


def test_recorded_checkpoint_is_compared_with_the_one_in_use(tmp_path, caplog):
    from i3dslam.loc.database import checkpoint_fingerprint

    used, other = tmp_path / "a.pt", tmp_path / "b.pt"
    used.write_bytes(b"weights a")
    other.write_bytes(b"weights b")
    meta = {"ckpt": str(used), "ckpt_sha256": checkpoint_fingerprint(used)}
    db = MapDatabase.load(
        MapDatabase(toy_db(5).desc_db, toy_db(5).T_world_key, meta).save(tmp_path / "db.npz")
    )
    db.check_checkpoint(used)
    with pytest.raises(DataError, match="db.npz: built with checkpoint .*--allow-other-ckpt"):
        db.check_checkpoint(other)
    db.check_checkpoint(other, allow_other=True)
    assert "used anyway" in caplog.text
    by_path = MapDatabase(db.desc_db, db.T_world_key, {"ckpt": str(used)})  # older databases
    with pytest.raises(DataError, match="not with"):
        by_path.check_checkpoint(other)
    toy_db(5).check_checkpoint(other)  # nothing recorded: nothing to compare
