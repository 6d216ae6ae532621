import pytest

from i3dslam.config import SimConfig, load_preset


@pytest.fixture(scope="session")
def tiny_config() -> SimConfig:
    return load_preset("sim", "tiny", SimConfig)


@pytest.fixture(scope="session")
def tiny_campus(tmp_path_factory, tiny_config):
    """A simulated tiny campus dataset shared by the tests that only read it."""
    from i3dslam.sim.simulate import simulate

    return simulate("campus", tiny_config, 0, tmp_path_factory.mktemp("sim") / "campus")
