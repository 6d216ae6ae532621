"""Network inputs: 360-degree images and map range projections as 64x64 equirect tensors.

Both domains share one convention (``i3dslam.geometry``): column 0 looks straight behind,
the centre column straight ahead, row 0 is the zenith. Equirect images (2:1) are squeezed
to the network's square input with area averaging, as the i3dLoc paper does; range images
are normalized by the model's range scale (``ModelConfig.range_scale_m``, in the checkpoint;
``DescriptorModel.range_scale_m``) so that 0 stays "no return".
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from ..models.config import DEFAULT_RANGE_SCALE_M

INPUT_SIZE = 64
MAX_RANGE_M = DEFAULT_RANGE_SCALE_M  # the model config owns it: pass model.range_scale_m


def image_input(rgb: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """``[H, W, 3]`` uint8 RGB -> ``[3, size, size]`` float32 in [0, 1]."""
    small = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small.transpose(2, 0, 1), dtype=np.float32) / 255.0


def range_input(range_m: np.ndarray, max_range_m: float = MAX_RANGE_M) -> np.ndarray:
    """``[H, W]`` metres (0 = empty) -> ``[1, H, W]`` float32 in [0, 1] (0 = empty)."""
    return (np.clip(range_m, 0.0, max_range_m) / max_range_m).astype(np.float32)[None]


def to_batch(arrays: list[np.ndarray], device: torch.device | str = "cpu") -> torch.Tensor:
    """Stack ``[C, H, W]`` arrays into a ``[B x C x H x W]`` float32 tensor on ``device``."""
    return torch.from_numpy(np.stack(arrays)).to(device=device, dtype=torch.float32)
