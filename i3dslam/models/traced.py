"""Batch-1 descriptor calls through a frozen TorchScript trace of the same network.

At batch 1 a descriptor is ~150 small operators, and the Python around them (module calls,
shape checks, the operator caches of the spherical layers) takes about a third of its time.
``torch.jit.trace`` records the operators of one call and ``torch.jit.freeze`` folds the
weights and the cached harmonic operators in as constants; replaying the trace runs the same
operators from C++ (``tests/test_models_speed.py``: the shipped checkpoints' descriptors to
float rounding). Tracing costs ~1 s once per model, function, input shape and weights.

Used only where a trace cannot go stale or lose gradients: batch 1, eval mode, no gradients,
CPU. Any change of a parameter or buffer in place (an optimizer step, ``load_state_dict``,
``.to``) changes its ``_version`` or storage and triggers a new trace (a parameter replaced
by a new object is not seen). ``DescriptorModel.trace_batch1 = False`` turns it off.
"""

from __future__ import annotations

import logging
import time
import warnings
import weakref
from collections.abc import Callable
from itertools import chain

import torch
from torch import nn

logger = logging.getLogger(__name__)

# model -> {(function name, shape, dtype): (its tensors, their key, traced function)}
_TRACES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class _Call(nn.Module):
    """``fn(x)`` as a module, for ``torch.jit.trace`` (the model is its only submodule)."""

    def __init__(self, model: nn.Module, fn: Callable[[torch.Tensor], object]):
        super().__init__()
        self.model, self.fn = model, fn

    def forward(self, x: torch.Tensor):
        return self.fn(x)


def can_trace(model: nn.Module, x: torch.Tensor) -> bool:
    """True where ``traced_call`` applies: batch 1 on the CPU, eval mode, no gradients."""
    return (
        getattr(model, "trace_batch1", False)
        and x.shape[0] == 1
        and x.device.type == "cpu"
        and not model.training
        and not torch.is_grad_enabled()
    )


def _weights_key(tensors: list[torch.Tensor]) -> tuple:
    return tuple((t.data_ptr(), t._version) for t in tensors)


def traced_call(model: nn.Module, name: str, fn: Callable, x: torch.Tensor):
    """``fn(x)`` (a function of ``model`` named ``name``) through its cached frozen trace."""
    traces = _TRACES.setdefault(model, {})
    key = (name, tuple(x.shape), x.dtype)
    entry = traces.get(key)  # (tensors, their key, trace)
    if entry is None or _weights_key(entry[0]) != entry[1]:
        t0 = time.perf_counter()
        tensors = list(chain(model.parameters(), model.buffers()))
        # plain (not inference-mode) constants, so that the trace runs under no_grad too
        with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # deprecation notice and shape-as-tensor notes
            example = x.clone()
            traced = _Call(model, fn).eval()
            traced = torch.jit.freeze(torch.jit.trace(traced, example, check_trace=False))
            traced(example)  # the first runs optimize the graph: not at the first frame
        entry = traces[key] = (tensors, _weights_key(tensors), traced)
        logger.debug("traced %s at %s in %.2f s", name, list(x.shape), time.perf_counter() - t0)
    return entry[2](x)
