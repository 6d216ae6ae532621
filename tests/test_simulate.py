import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from i3dslam.config import save_config
from i3dslam.dataset import Dataset
from i3dslam.errors import DataError, SimulationError
from i3dslam.sim.simulate import derive_seed, simulate

I3DSLAM = Path(sys.executable).parent / "i3dslam"


def digest(root):
    files = sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest() for p in files}


def test_tiny_campus_is_a_valid_dataset(tiny_campus, tiny_config):
    ds = Dataset.open(tiny_campus)
    plan = tiny_config.worlds["campus"].traversals
    assert len(ds.split("train")) == len(plan.train) and len(ds.split("eval")) == len(plan.eval)
    for seq in ds.sequences.values():
        assert len(seq) == tiny_config.max_frames_per_traversal
        assert seq.meta.camera.width == tiny_config.camera.width
        assert seq.load_image(0).shape == (tiny_config.camera.height, tiny_config.camera.width, 3)
    assert len(ds.map_points()) > 1000
    assert (tiny_campus / "sim_config.yaml").is_file()
    assert [s.meta.condition for s in ds.split("eval")] == plan.eval


def test_traversals_go_both_ways(tiny_campus):
    ds = Dataset.open(tiny_campus, load_map=False)
    forward, backward = ds.split("train")[:2]
    assert forward.meta.notes["reverse"] is False and backward.meta.notes["reverse"] is True
    step_f = np.diff(forward.poses_gt.positions_xyz[:2], axis=0)[0]
    step_b = np.diff(backward.poses_gt.positions_xyz[:2], axis=0)[0]
    assert not np.allclose(step_f, step_b)


def test_same_seed_same_bytes(tiny_campus, tiny_config, tmp_path):
    again = simulate("campus", tiny_config, 0, tmp_path / "again")
    assert digest(again) == digest(tiny_campus)


def test_render_workers_give_the_same_bytes_and_exit_quietly(tiny_config, tmp_path):
    """Two render processes write what one writes; when they are done they exit without
    the stack trace pycolmap's signal handler prints if the pool kills them (the CLI
    imports pycolmap, so its workers do too)."""
    campus = tiny_config.worlds["campus"]
    one_traversal = campus.traversals.model_copy(update={"train": [], "eval": ["overcast"]})
    config = tiny_config.model_copy(
        update={
            "max_frames_per_traversal": 4,
            "worlds": {"campus": campus.model_copy(update={"traversals": one_traversal})},
        }
    )
    one = digest(simulate("campus", config, 0, tmp_path / "one"))
    save_config(config.model_copy(update={"workers": 2}), tmp_path / "two.yaml")
    cmd = [str(I3DSLAM), "sim", "--world", "campus", "--preset", str(tmp_path / "two.yaml")]
    run = subprocess.run([*cmd, "--out", str(tmp_path / "two")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "SIGTERM" not in run.stderr and "Aborted" not in run.stderr
    two = digest(tmp_path / "two")
    two.pop("sim_config.yaml"), one.pop("sim_config.yaml")  # they differ in `workers`
    assert two == one


def test_other_seed_other_world(tiny_config, tmp_path):
    config = tiny_config.model_copy(update={"max_frames_per_traversal": 2})
    a = digest(simulate("campus", config, 1, tmp_path / "a"))
    b = digest(simulate("campus", config, 2, tmp_path / "b"))
    assert a["map/map.pcd"] != b["map/map.pcd"]


@pytest.mark.parametrize("world", ["largescale", "multistory"])
def test_other_worlds_simulate(world, tiny_config, tmp_path):
    config = tiny_config.model_copy(update={"max_frames_per_traversal": 3})
    ds = Dataset.open(simulate(world, config, 0, tmp_path / world))
    assert all(len(s) == 3 for s in ds.sequences.values())
    assert {s.meta.world for s in ds.sequences.values()} == {world}


def test_refuses_to_overwrite_and_keeps_files(tiny_config, tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    with pytest.raises(DataError, match="exists and is not empty"):
        simulate("campus", tiny_config, 0, out)
    assert (out / "precious.txt").read_text() == "keep me"


def test_indoor_condition_outdoors_fails_before_writing(tiny_config, tmp_path):
    from i3dslam.config import TraversalPlan, WorldPreset

    bad = WorldPreset(route_length_m=20, traversals=TraversalPlan(train=["indoor_day"], eval=[]))
    config = tiny_config.model_copy(update={"worlds": {"campus": bad}})
    with pytest.raises(SimulationError, match="indoor_day"):
        simulate("campus", config, 0, tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_unknown_condition(tiny_config, tmp_path):
    from i3dslam.config import TraversalPlan, WorldPreset

    bad = WorldPreset(route_length_m=20, traversals=TraversalPlan(train=["sunny_mars"], eval=[]))
    config = tiny_config.model_copy(update={"worlds": {"campus": bad}})
    with pytest.raises(SimulationError, match="sunny_mars"):
        simulate("campus", config, 0, tmp_path / "never")


def test_derived_seeds_are_independent():
    seeds = {derive_seed(0, s, i) for s in range(5) for i in range(20)}
    assert len(seeds) == 100


def test_first_index_gives_new_traversals_of_the_same_world(tiny_campus, tiny_config, tmp_path):
    """traversals.first_index: same world and map, traversals from that index on (here
    index 2, which the tiny preset renders as its eval traversal: the same frames)."""
    campus = tiny_config.worlds["campus"]
    plan = campus.traversals.model_copy(update={"train": [], "eval": ["night"], "first_index": 2})
    worlds = {"campus": campus.model_copy(update={"traversals": plan})}
    config = tiny_config.model_copy(update={"worlds": worlds, "max_frames_per_traversal": 3})
    extra = simulate("campus", config, 0, tmp_path / "extra")
    assert digest(extra)["map/map.pcd"] == digest(tiny_campus)["map/map.pcd"]
    (seq,) = Dataset.open(extra, load_map=False).split("eval")
    (original,) = Dataset.open(tiny_campus, load_map=False).split("eval")
    assert seq.meta.notes["traversal_index"] == original.meta.notes["traversal_index"] == 2
    assert seq.meta.seed == original.meta.seed
    assert np.array_equal(seq.load_image(2), original.load_image(2))
    first = Dataset.open(tiny_campus, load_map=False).split("train")[0]  # index 0
    assert not np.allclose(seq.poses_gt.positions_xyz[:3], first.poses_gt.positions_xyz[:3])
