import numpy as np
import pytest
from oracle import place_code

from i3dslam.config import SimConfig, load_preset
from i3dslam.dataset import Dataset
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.map_keyframes import map_keyframe_poses


@pytest.fixture(scope="session")
def tiny_config() -> SimConfig:
    return load_preset("sim", "tiny", SimConfig)


@pytest.fixture(scope="session")
def tiny_campus(tmp_path_factory, tiny_config):
    """A simulated tiny campus dataset shared by the tests that only read it."""
    from i3dslam.sim.simulate import simulate

    return simulate("campus", tiny_config, 0, tmp_path_factory.mktemp("sim") / "campus")


@pytest.fixture(scope="module")
def campus(tiny_campus):
    return Dataset.open(tiny_campus, load_map=False)


@pytest.fixture(scope="module")
def oracle_db(campus):
    T_world_key = map_keyframe_poses(campus.lidar_poses, 1.0)
    keys = T_world_key[:, :3, 3]
    return MapDatabase(np.stack([place_code(k, keys) for k in keys]), T_world_key), keys
