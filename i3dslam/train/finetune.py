"""Fine-tuning: start a run from a checkpoint's weights (``i3dslam train --init CKPT``).

The run's model config must be the checkpoint's, up to the size of the condition
classifier (a user's site has its own conditions: that small head starts afresh when the
number differs). Anything else that differs is a ``ConfigError`` naming the first key.

``best_on_validation`` picks the general checkpoint to fine-tune from (its stored validation
score), ``from_scratch_config`` the same run from random weights (the baseline of
``eval/bench_finetune.py``).
"""

from __future__ import annotations

import logging
from pathlib import Path

from ..errors import ConfigError
from ..models import DescriptorModel, ModelConfig, load_checkpoint
from .config import TrainConfig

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


def init_from_checkpoint(
    model: DescriptorModel, config: ModelConfig, ckpt: Path, parts: str = "all"
) -> None:
    """Load the weights of ``ckpt`` into ``model`` (built from ``config``) in place:
    ``parts="all"`` every weight, ``"head"`` the range head only (the transfer's config,
    e.g. its widths, may then differ)."""
    source, source_config, _ = load_checkpoint(ckpt, model.device)
    ours = config.model_dump(mode="json")
    theirs = source_config.model_dump(mode="json")
    ours["transfer"].pop("n_conditions"), theirs["transfer"].pop("n_conditions")
    if parts == "head":
        ours.pop("transfer"), theirs.pop("transfer")
    diff = _differences(ours, theirs)
    if diff:
        raise ConfigError(
            f"{ckpt}: --init checkpoint does not fit the train config's model: "
            f"model.{diff[0]} (train config vs checkpoint)"
        )
    if parts == "head":
        model.head.load_state_dict(source.head.state_dict())
        logger.info("range head initialized from %s (the transfer starts afresh)", ckpt)
        return
    state = source.state_dict()
    fresh = model.state_dict()
    if any(k.startswith(_CLASSIFIER) and fresh[k].shape != v.shape for k, v in state.items()):
        state = {k: (fresh[k] if k.startswith(_CLASSIFIER) else v) for k, v in state.items()}
        logger.info(
            "condition classifier starts afresh (%d conditions here)", config.transfer.n_conditions
        )
    model.load_state_dict(state, strict=True)
    logger.info("initialized from %s", ckpt)


def validation_score(ckpt: Path) -> float | None:
    """The validation score (``val.score``: mean recall@1 over world types) that training
    with ``--val-data`` stored in ``ckpt``; None when it has none."""
    score = load_checkpoint(ckpt)[2].get("val", {}).get("score")
    return None if score is None else float(score)


def best_on_validation(candidates: list[Path]) -> tuple[Path, float | None]:
    """The candidate checkpoint of the best stored validation score and that score (ties:
    the first; checkpoints without a score rank last). Raises ``ConfigError`` on none."""
    if not candidates:
        raise ConfigError("no candidate checkpoints to choose from")
    scores = [validation_score(Path(c)) for c in candidates]
    for c, s in zip(candidates, scores):
        logger.info("%s: validation score %s", c, s)
    best = max(range(len(candidates)), key=lambda i: (scores[i] is not None, scores[i] or 0, -i))
    return Path(candidates[best]), scores[best]


def from_scratch_config(finetune: TrainConfig, general: TrainConfig) -> TrainConfig:
    """``finetune``'s run (epochs, tuples, data: about its time) for random weights, at the
    learning rates of ``general`` (the preset that trains the model from scratch)."""
    stages = {
        s: getattr(finetune, s).model_copy(update={"lr": getattr(general, s).lr})
        for s in ("transfer_stage", "descriptor_stage")
    }
    return finetune.model_copy(update=stages)
