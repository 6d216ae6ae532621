"""Errors of the model stage (bad inputs to a model, bad or mismatched checkpoints)."""

from ..errors import I3dslamError


class ModelError(I3dslamError):
    """A model got inputs it cannot use, or a checkpoint is corrupt or does not fit its config."""
