"""Error hierarchy. The CLI maps every ``I3dslamError`` to one line and exit code 1."""


class I3dslamError(Exception):
    """Base class of all errors i3dslam raises on purpose (bad input, bad config, ...)."""


class ConfigError(I3dslamError):
    """A configuration file or value is missing, malformed or invalid."""


class DataError(I3dslamError):
    """A dataset, trajectory, map or image is missing, malformed or inconsistent."""


class SimulationError(I3dslamError):
    """The simulator was asked for something it cannot produce (unknown world, condition...)."""
