import pytest

from i3dslam.config import SimConfig, available_presets, load_config, load_preset, save_config
from i3dslam.errors import ConfigError


@pytest.mark.parametrize("name", ["tiny", "small", "paper"])
def test_presets_load(name):
    config = load_preset("sim", name, SimConfig)
    assert set(config.worlds) == {"campus", "largescale", "multistory"}


def test_paper_preset_matches_paper_split_sizes():
    worlds = load_preset("sim", "paper", SimConfig).worlds
    sizes = {w: (len(p.traversals.train), len(p.traversals.eval)) for w, p in worlds.items()}
    assert sizes == {"campus": (10, 5), "largescale": (6, 2), "multistory": (6, 2)}


def test_outdoor_eval_conditions_unseen_in_training():
    for preset in ("small", "paper"):
        for world in ("campus", "largescale"):
            plan = load_preset("sim", preset, SimConfig).worlds[world].traversals
            assert not set(plan.train) & set(plan.eval)


def test_validation_preset_is_new_traversals_of_the_small_campus():
    """Same world as `small` (route length, camera), traversal indices after the small
    preset's, conditions unseen in its training split."""
    small = load_preset("sim", "small", SimConfig)
    val = load_preset("sim", "validation", SimConfig)
    s, v = small.worlds["campus"], val.worlds["campus"]
    assert v.route_length_m == s.route_length_m and val.camera == small.camera
    assert val.lidar == small.lidar
    assert v.traversals.first_index >= len(s.traversals.train) + len(s.traversals.eval)
    assert v.traversals.train == [] and not set(v.traversals.eval) & set(s.traversals.train)


def test_vo_validation_preset_is_the_small_campus_setup_in_daylight():
    """Held-out VO traversals: the small preset's camera, LiDAR and route length (with
    another seed, another world), day conditions only (the VO target's)."""
    small = load_preset("sim", "small", SimConfig)
    vo_val = load_preset("sim", "vo_validation", SimConfig)
    assert vo_val.camera == small.camera and vo_val.lidar == small.lidar
    campus = vo_val.worlds["campus"]
    assert campus.route_length_m == small.worlds["campus"].route_length_m
    conditions = campus.traversals.train + campus.traversals.eval
    assert conditions and not {"night", "fog"} & set(conditions)


def test_unknown_key_is_named(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("camera: {widht: 10}\nworlds: {}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: camera.widht: unknown key"):
        load_config(path, SimConfig)


def test_invalid_value_is_named(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("camera: {width: 100, height: 20}\nworlds: {}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: camera: .*2:1"):
        load_config(path, SimConfig)
    path.write_text("workers: zero\nworlds: {}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: workers:"):
        load_config(path, SimConfig)


def test_unknown_world_and_missing_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("worlds: {moon: {route_length_m: 1, traversals: {train: [], eval: []}}}\n")
    with pytest.raises(ConfigError, match="worlds.moon"):
        load_config(path, SimConfig)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "none.yaml", SimConfig)
    with pytest.raises(ConfigError, match="no sim preset 'nope'"):
        load_preset("sim", "nope", SimConfig)
    path.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(path, SimConfig)


def test_save_and_reload(tmp_path):
    config = load_preset("sim", "tiny", SimConfig)
    assert load_config(save_config(config, tmp_path / "c.yaml"), SimConfig) == config
    assert "tiny" in available_presets("sim")
