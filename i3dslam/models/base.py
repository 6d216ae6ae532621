"""Base class of the descriptor models: one global descriptor per image or range projection."""

from __future__ import annotations

from contextlib import contextmanager

import torch
from torch import nn

from .errors import ModelError
from .traced import can_trace, traced_call


@contextmanager
def native_convolutions(when: bool = True):
    """torch's own (im2col) CPU convolutions instead of oneDNN's while ``when`` and no
    gradients are needed: at batch 1 torch hands convolutions of over 20 480 input values
    to oneDNN, which re-packs the weights at every call (~10 % of a batch-1 descriptor).
    Both compute the same convolution (to float rounding)."""
    if not when or torch.is_grad_enabled():
        yield
        return
    enabled = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = False
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = enabled


class DescriptorModel(nn.Module):
    """A model that maps equirect images and LiDAR range projections to global descriptors.

    Subclasses implement ``_describe_images`` and ``_describe_ranges``; the public methods
    check shape, dtype and device first so that a wrong input fails with a clear message
    instead of deep inside a convolution. ``has_transfer`` says whether the model has the
    cross-domain transfer (and hence the transfer losses apply).
    """

    has_transfer: bool = False
    # batch-1 inference through a frozen trace (traced.py): only for models whose describe
    # functions are torch operators alone (a trace replays those, not Python logic)
    trace_batch1: bool = False
    range_scale_m: float = 30.0  # set from ModelConfig.range_scale_m by get_model

    def __init__(self, height: int, width: int, descriptor_dim: int, image_scale: int = 1):
        super().__init__()
        self.height = height  # range projections: [B x 1 x height x width]
        self.width = width
        self.image_height = image_scale * height  # images: [B x 3 x image_height x image_width]
        self.image_width = image_scale * width
        self.descriptor_dim = descriptor_dim

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype

    def describe_images(self, x: torch.Tensor) -> torch.Tensor:
        """Global descriptors of camera images.

        Args:
            x: ``[B x 3 x H_img x W_img]`` equirect RGB in [0, 1] (``image_height`` x
                ``image_width``), the model's dtype and device.
        Returns:
            ``[B x D]`` L2-normalized descriptors.
        """
        self.check_input(x, self.image_shape, "images")
        return self._batch1_call("images", self._describe_images, x)

    def describe_images_and_ranges(
        self, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Descriptors of camera images and, if the model predicts one, their range image.

        Args:
            x: ``[B x 3 x H x W]`` as for ``describe_images``.
        Returns:
            ``([B x D] descriptors, [B x 1 x H x W] range predictions)``; models without the
            cross-domain transfer return None for the ranges.
        """
        return self.describe_images(x), None

    def describe_ranges(self, y: torch.Tensor) -> torch.Tensor:
        """Global descriptors of LiDAR range projections.

        Args:
            y: ``[B x 1 x H x W]`` ranges (normalized, 0 = no return), model dtype and device.
        Returns:
            ``[B x D]`` L2-normalized descriptors.
        """
        self.check_input(y, self.range_shape, "ranges")
        return self._batch1_call("ranges", self._describe_ranges, y)

    def _batch1_call(self, name: str, fn, x: torch.Tensor):
        """``fn(x)``; at batch 1 with torch's own convolutions, and on the CPU in eval mode
        without gradients through its frozen trace (``traced.py``)."""
        with native_convolutions(x.shape[0] == 1):
            if can_trace(self, x):
                return traced_call(self, name, fn, x)
            return fn(x)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(3, H_img, W_img)`` of one camera image input."""
        return 3, self.image_height, self.image_width

    @property
    def range_shape(self) -> tuple[int, int, int]:
        """``(1, H, W)`` of one range projection (and of a range prediction)."""
        return 1, self.height, self.width

    def check_input(self, t: torch.Tensor, shape: tuple[int, int, int], what: str) -> None:
        """Raise ``ModelError`` unless ``t`` is ``[B x *shape]`` of our dtype and device."""
        param = self._probe_parameter()
        channels, *size = shape
        if (
            isinstance(t, torch.Tensor)
            and t.ndim == 4
            and t.shape[0] >= 1
            and tuple(t.shape[1:]) == (channels, *size)
            and t.dtype == param.dtype
            and t.device == param.device
        ):
            return  # the common case, without building the messages (batch-1 latency)
        want = f"[B x {channels} x {size[0]} x {size[1]}] {self.dtype} on {self.device}"
        if not isinstance(t, torch.Tensor):
            raise ModelError(f"{what}: expected a tensor {want}, got {type(t).__name__}")
        got = f"{list(t.shape)} {t.dtype} on {t.device}"
        if t.ndim != 4 or t.shape[0] < 1 or tuple(t.shape[1:]) != (channels, *size):
            hint = (
                " (channels last? use x.permute(0, 3, 1, 2))"
                if t.ndim == 4 and t.shape[-1] == channels
                else ""
            )
            raise ModelError(f"{what}: expected {want}, got {got}{hint}")
        if t.dtype != self.dtype:
            raise ModelError(f"{what}: expected dtype {self.dtype}, got {got}")
        if t.device != self.device:
            raise ModelError(f"{what}: expected device {self.device}, got {got}")

    def _probe_parameter(self) -> torch.Tensor:
        """The first parameter (its dtype and device are the model's), found once: walking
        the module tree for it costs more than a batch-1 spherical layer."""
        probe = self.__dict__.get("_probe")  # a list: a Parameter attribute would register
        if not probe:
            probe = self.__dict__["_probe"] = [next(self.parameters())]
        return probe[0]

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _describe_ranges(self, y: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError
