"""Factor-graph back end: fuses monocular VO keyframes with map-frame position priors.

See ``isam`` for the design (``aligner``: segment alignment, ``relocalization``: when a
segment leaves a wrong alignment, both numpy;
``smoother``: the iSAM2 Sim(3) graph). Entry points: ``get_backend(config)`` for the online
``FusionBackend`` and ``fuse(odometry, priors, config)`` for standalone fusion.
"""

from __future__ import annotations

from .alignment import Sim3Alignment, ransac_umeyama, umeyama
from .config import BackendConfig
from .fuse import FuseResult, fuse
from .isam import FusionBackend
from .priors import PriorSet, match_priors, read_priors, write_priors
from .state import BackendError, BackendStats, PositionPrediction


def get_backend(config: BackendConfig, metric_scale: bool = False) -> FusionBackend:
    """A ``FusionBackend`` built from ``config`` (``metric_scale``: odometry is metric)."""
    return FusionBackend(config, metric_scale=metric_scale)


__all__ = [
    "BackendConfig",
    "BackendError",
    "BackendStats",
    "FuseResult",
    "FusionBackend",
    "PositionPrediction",
    "PriorSet",
    "Sim3Alignment",
    "fuse",
    "get_backend",
    "match_priors",
    "ransac_umeyama",
    "read_priors",
    "umeyama",
    "write_priors",
]
