"""Training samples of many worlds: low-resolution rendering, seed splits, files."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.config import CONFIG_DIR, load_config
from i3dslam.errors import ConfigError
from i3dslam.loc.inputs import image_input, range_input
from i3dslam.projection import MapProjector, roll_equirect
from i3dslam.sim.compiled_projection import CompiledMapProjector
from i3dslam.sim.samples import sample_traversal, simulate_samples
from i3dslam.sim.samples_config import RESERVED_SEEDS, SamplesConfig, load_samples_config
from i3dslam.sim.variety import draw_look, draw_style
from i3dslam.sim.worlds import build_world
from i3dslam.train.tuples import TrainingSamples

TINY = {
    "camera": {"width": 384, "height": 192, "rate_hz": 5.0},
    "lidar": {"azimuth_resolution_deg": 0.4, "scan_spacing_m": 2.0, "voxel_size_m": 0.2},
    "data": {"sample_spacing_m": 5.0},
    "variety": {"enabled": True},
    "worlds": {
        "campus": {
            "route_length_m": 40.0,
            "train_conditions": ["sunny_noon", "overcast", "dusk"],
            "traversals_per_world": 2,
            "eval_conditions": ["night"],
        }
    },
    "seeds": {"train": {"campus": [11]}, "val": {"campus": [12]}, "test": {"campus": [13]}},
}


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(np.float64).ravel(), b.astype(np.float64).ravel()
    a, b = a - a.mean(), b - b.mean()
    return float(a @ b / np.sqrt((a @ a) * (b @ b)))


@pytest.fixture(scope="module")
def tiny_config() -> SamplesConfig:
    return SamplesConfig.model_validate(TINY)


@pytest.fixture(scope="module")
def tiny_file(tiny_config, tmp_path_factory):
    return simulate_samples("campus", 11, tiny_config, tmp_path_factory.mktemp("s") / "c.npz")


def test_file_has_training_sample_arrays_and_positives(tiny_file, tiny_config):
    with np.load(tiny_file) as f:
        key, meta = str(f["key"]), json.loads(str(f["meta"]))
    samples = TrainingSamples.load(tiny_file, key)
    assert samples is not None
    S, R = len(samples), len(tiny_config.data.rotations_deg)
    assert samples.images.shape == (S, R, 3, 64, 64) and samples.images.dtype == np.uint8
    assert samples.ranges.shape == (S, R, 1, 64, 64) and samples.ranges.dtype == np.float16
    assert meta["split"] == "train" and meta["seed"] == 11 and len(meta["conditions"]) == 2
    assert all(1.2 <= h <= 2.0 for h in meta["camera_height_m"])
    # Positives: most samples have one of the other traversal within d_pos_m.
    xyz, seq = samples.positions_xyz, samples.sequence_index
    d = np.linalg.norm(xyz[:, None] - xyz[None], axis=2)
    has_pos = ((d < tiny_config.data.d_pos_m) & (seq[:, None] != seq[None])).any(1)
    assert set(seq) == {0, 1} and has_pos.mean() > 0.8


def test_same_seed_same_bytes_and_complete_file_kept(tiny_file, tiny_config, tmp_path):
    again = simulate_samples("campus", 11, tiny_config, tmp_path / "c.npz")
    with np.load(tiny_file) as a, np.load(again) as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert a[k].tobytes() == b[k].tobytes(), k
    mtime = again.stat().st_mtime_ns
    simulate_samples("campus", 11, tiny_config, again)  # complete: kept, not rebuilt
    assert again.stat().st_mtime_ns == mtime


def test_low_resolution_samples_agree_with_full_resolution_render(tiny_file, tiny_config):
    """Sample images and ranges vs a 1024x512 render of the same pose squeezed to 64x64."""
    with np.load(tiny_file) as f:
        images, ranges = f["images"], f["ranges"]
        seq, frames = f["sequence_index"], f["frame_index"]
        condition = json.loads(str(f["meta"]))["conditions"][0]
    world = build_world("campus", 11, 40.0, draw_style(tiny_config.variety, 11))
    camera = tiny_config.camera.model_copy(update={"width": 1024, "height": 512})
    full = tiny_config.model_copy(update={"camera": camera})
    look = draw_look(tiny_config.variety, 11, 0, 1.6)
    traversal = sample_traversal(world, condition, 0, look, full, 11)
    max_range = tiny_config.data.max_range_m
    for i in np.flatnonzero(seq == 0)[:2]:
        T = traversal.poses_gt.T_world_cam[frames[i]]
        rgb = traversal.load_image(int(frames[i]))
        assert ncc(images[i, 0], image_input(rgb, 64)) >= 0.9
        assert ncc(images[i, 3], image_input(roll_equirect(rgb, np.pi / 2), 64)) >= 0.9
        # Nearest return of each 8 x 16 block of the full-resolution range image.
        block = traversal.renderer.range_image(T).reshape(64, 8, 64, 16).min(axis=(1, 3))
        rendered = range_input(np.where(np.isfinite(block), block, 0.0), max_range)[0]
        mapped = ranges[i, 0, 0].astype(np.float32)
        seen = mapped > 0
        assert seen.mean() > 0.3 and ncc(mapped[seen], rendered[seen]) >= 0.9


def test_general_seed_splits_are_disjoint_and_avoid_benchmark_seeds():
    config = load_samples_config(CONFIG_DIR / "sim" / "general.yaml")
    seen: dict[tuple[str, int], str] = {}
    for split, by_world in config.seeds.items():
        assert set(by_world) == {"campus", "largescale", "multistory"}
        for world, seeds in by_world.items():
            assert not RESERVED_SEEDS & set(seeds)
            for s in seeds:
                assert (world, s) not in seen, f"{world} {s} in {seen.get((world, s))} and {split}"
                seen[world, s] = split
    assert sum(len(v) for v in config.seeds["train"].values()) >= 36


@pytest.mark.parametrize(
    "seeds, message",
    [
        ({"train": {"campus": [11, 13]}, "test": {"campus": [13]}}, "seed 13 is in both"),
        ({"train": {"campus": [7]}}, "reserved"),
    ],
)
def test_overlapping_or_reserved_seeds_are_rejected_at_load(tmp_path, seeds, message):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**TINY, "seeds": seeds}))
    with pytest.raises(ConfigError, match=message):
        load_config(path, SamplesConfig)


def test_eval_condition_that_is_trained_on_is_rejected(tmp_path):
    bad = json.loads(json.dumps(TINY))
    bad["worlds"]["campus"]["eval_conditions"] = ["overcast"]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="trained on"):
        load_config(path, SamplesConfig)


@pytest.mark.parametrize("seed, split", [(13, "train"), (12, "train"), (11, "test"), (99, "val")])
def test_seed_of_another_split_is_refused(tiny_config, tmp_path, seed, split):
    out = tmp_path / "x.npz"
    with pytest.raises(ConfigError, match="refusing"):
        simulate_samples("campus", seed, tiny_config, out, split)
    assert not out.exists()


def test_compiled_projector_equals_map_projector():
    rng = np.random.default_rng(0)
    points = rng.uniform([-40, -40, -2], [40, 40, 12], (200_000, 3)).astype(np.float32)
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = [3.0, -2.0, 1.6]
    expected = MapProjector(points).project(T, 30.0, 64, 192)
    got = CompiledMapProjector(points).project(T, 30.0, 64, 192)
    assert (expected > 0).mean() > 0.5 and (got == expected).mean() > 0.999


def test_default_style_keeps_the_preset_world_and_variety_changes_it(tiny_config):
    preset = build_world("campus", 3, 40.0)
    default = build_world(
        "campus", 3, 40.0, draw_style(tiny_config.variety.model_copy(update={"enabled": False}), 3)
    )
    assert preset.static_mesh.vertices.tobytes() == default.static_mesh.vertices.tobytes()
    varied = build_world("campus", 3, 40.0, draw_style(tiny_config.variety, 3))
    assert varied.material_tint is not None and preset.material_tint is None
    assert varied.static_mesh.n_triangles != preset.static_mesh.n_triangles


def test_cli_rejects_unknown_split_and_world_in_one_line(tmp_path):
    general = "general"  # a preset name works from any folder
    for args, message in ((["--split", "tune"], "--split tune"), (["--worlds", "moon"], "moon")):
        result = CliRunner().invoke(
            app, ["samples", "--config", general, "--out", str(tmp_path), *args]
        )
        assert result.exit_code == 1 and message in result.output
        assert "Traceback" not in result.output
