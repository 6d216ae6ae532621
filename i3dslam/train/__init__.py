"""Training of the descriptor models: samples and tuples, the two-stage trainer, presets.

Entry point: ``train(dataset_dir, TrainConfig, out_ckpt) -> Path``; presets in
``configs/train/`` (``load_train_config``).
"""

from .config import DataConfig, StageConfig, TrainConfig, TupleConfig
from .trainer import train

__all__ = ["DataConfig", "StageConfig", "TrainConfig", "TupleConfig", "load_train_config", "train"]


def load_train_config(name_or_path) -> TrainConfig:
    """A preset name of ``configs/train/`` or a YAML path -> validated ``TrainConfig``."""
    from ..config import load_preset

    return load_preset("train", name_or_path, TrainConfig)
