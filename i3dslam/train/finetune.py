"""Fine-tuning: start a run from a checkpoint's weights (``i3dslam train --init CKPT``).

The run's model config must be the checkpoint's, up to the size of the condition
classifier (a user's site has its own conditions: that small head starts afresh when the
number differs). Anything else that differs is a ``ConfigError`` naming the first key.
"""

from __future__ import annotations

import logging
from pathlib import Path

from ..errors import ConfigError
from ..models import DescriptorModel, ModelConfig, load_checkpoint

logger = logging.getLogger(__name__)

_CLASSIFIER = "transfer.condition_head."


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    keys = sorted(set(a) | set(b))
    out = []
    for k in keys:
        if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
            out += _differences(a[k], b[k], f"{prefix}{k}.")
        elif a.get(k) != b.get(k):
            out.append(f"{prefix}{k} ({a.get(k)} vs {b.get(k)})")
    return out


def init_from_checkpoint(model: DescriptorModel, config: ModelConfig, ckpt: Path) -> None:
    """Load the weights of ``ckpt`` into ``model`` (built from ``config``) in place."""
    source, source_config, _ = load_checkpoint(ckpt, model.device)
    ours = config.model_dump(mode="json")
    theirs = source_config.model_dump(mode="json")
    ours["transfer"].pop("n_conditions"), theirs["transfer"].pop("n_conditions")
    diff = _differences(ours, theirs)
    if diff:
        raise ConfigError(
            f"{ckpt}: --init checkpoint does not fit the train config's model: "
            f"model.{diff[0]} (train config vs checkpoint)"
        )
    state = source.state_dict()
    fresh = model.state_dict()
    if any(k.startswith(_CLASSIFIER) and fresh[k].shape != v.shape for k, v in state.items()):
        state = {k: (fresh[k] if k.startswith(_CLASSIFIER) else v) for k, v in state.items()}
        logger.info(
            "condition classifier starts afresh (%d conditions here)", config.transfer.n_conditions
        )
    model.load_state_dict(state, strict=True)
    logger.info("initialized from %s", ckpt)
