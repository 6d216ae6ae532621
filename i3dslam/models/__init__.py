"""i3dLoc descriptor models and losses: transfer, spherical CNN, NetVLAD, baselines.

Entry points: ``get_model(ModelConfig) -> DescriptorModel`` (``describe_images``,
``describe_ranges``), the loss functions in ``losses``, ``save_checkpoint`` /
``load_checkpoint``.
"""

from .base import DescriptorModel
from .checkpoint import load_checkpoint, save_checkpoint
from .config import (
    CNNConfig,
    LossConfig,
    ModelConfig,
    NetVLADConfig,
    SphericalConfig,
    TransferConfig,
    tiny_model_config,
)
from .errors import ModelError
from .factory import count_parameters, get_model

__all__ = [
    "CNNConfig",
    "DescriptorModel",
    "LossConfig",
    "ModelConfig",
    "ModelError",
    "NetVLADConfig",
    "SphericalConfig",
    "TransferConfig",
    "count_parameters",
    "get_model",
    "load_checkpoint",
    "save_checkpoint",
    "tiny_model_config",
]
