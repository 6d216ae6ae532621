"""Save and load descriptor models with their config (``torch.load(weights_only=True)``).

A checkpoint is a plain dict: ``format``, ``version``, ``config_json`` (the ``ModelConfig``
as JSON), ``dtype`` (its name), ``state_dict`` and ``extra`` (plain Python types and
tensors only, e.g. epoch, loss config dump, metrics). Loading rebuilds the model with
``get_model`` and loads the weights strictly; anything that does not fit is a ``ModelError``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from pydantic import ValidationError

from .base import DescriptorModel
from .config import ModelConfig
from .errors import ModelError
from .factory import get_model, resolve_device

logger = logging.getLogger(__name__)

FORMAT = "i3dslam-descriptor-model"
VERSION = 1


def save_checkpoint(
    path: str | Path,
    model: DescriptorModel,
    config: ModelConfig,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``model``'s weights, ``config`` and ``extra`` to ``path`` (parents created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config_json": config.model_dump_json(),
        "dtype": str(model.dtype).removeprefix("torch."),
        "state_dict": state,
        "extra": dict(extra or {}),
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)  # atomic: a crash mid-write never leaves a truncated checkpoint
    return path


def load_checkpoint(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[DescriptorModel, ModelConfig, dict[str, Any]]:
    """Rebuild the model saved at ``path`` on ``device`` (in eval mode).

    Raises:
        ModelError: missing, corrupt, foreign or mismatched checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: checkpoint not found")
    device = resolve_device(device)
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises many kinds (pickle, zip, EOF, Runtime) on bad files
        raise ModelError(f"{path}: not a readable checkpoint ({_short_load_error(exc)})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelError(f"{path}: not an i3dslam model checkpoint (no format '{FORMAT}')")
    if payload.get("version") != VERSION:
        raise ModelError(f"{path}: checkpoint version {payload.get('version')}, expected {VERSION}")
    try:
        config = ModelConfig.model_validate_json(payload["config_json"])
        dtype = getattr(torch, payload["dtype"])
        state_dict, extra = payload["state_dict"], payload["extra"]
    except (KeyError, TypeError, AttributeError, ValidationError) as exc:
        raise ModelError(f"{path}: checkpoint config or fields invalid ({exc})") from None
    if not isinstance(dtype, torch.dtype):
        raise ModelError(f"{path}: checkpoint dtype '{payload['dtype']}' is not a torch dtype")
    model = get_model(config, device=device, dtype=dtype)
    try:
        model.load_state_dict(state_dict, strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise ModelError(
            f"{path}: weights do not fit config model '{config.name}': {exc}"
        ) from None
    logger.info("loaded %s model from %s", config.name, path)
    return model.eval(), config, extra


def _short_load_error(exc: Exception) -> str:
    """What ``torch.load`` objected to, in one line, without its advice to load the file
    with ``weights_only=False`` (never to be taken for a file of unknown origin)."""
    text = str(exc)
    if "WeightsUnpickler error:" in text:
        detail = text.split("WeightsUnpickler error:", 1)[1].strip().split(". ")[0]
        return f"refused by the safe loader: {' '.join(detail.split())}"
    if isinstance(exc, EOFError):
        return "file is empty or truncated"
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[0][:200] if lines else 'unreadable'}"


CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
SHIPPED_METHODS = ("i3dloc", "netvlad", "twobranch", "i3dnet")


def shipped_checkpoint(method: str = "i3dloc") -> Path:
    """``i3dslam/checkpoints/<method>_small.pt`` (trained on the simulated campus ``small``
    preset); ``ModelError`` for an unknown method or one that is not shipped."""
    if method not in SHIPPED_METHODS:
        raise ModelError(f"unknown method '{method}' (choose {', '.join(SHIPPED_METHODS)})")
    path = CHECKPOINT_DIR / f"{method}_small.pt"
    if not path.is_file():
        shipped = sorted(p.stem.removesuffix("_small") for p in CHECKPOINT_DIR.glob("*_small.pt"))
        raise ModelError(
            f"no shipped checkpoint for method '{method}' (shipped: "
            f"{', '.join(shipped) or 'none'}); train one with 'i3dslam train' "
            "and pass --ckpt"
        )
    return path
