"""An oracle place recognizer on the tiny simulated campus: descriptors from each frame's true
position, to test everything downstream of the descriptor."""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from i3dslam.loc.inputs import image_input
from i3dslam.models.base import DescriptorModel


def place_code(position_xyz: np.ndarray, keys_xyz: np.ndarray, width_m: float = 2.0):
    """Unit descriptor ``[K]`` of a position: Gaussian affinity to each map keyframe, so the
    inner product of two codes peaks when the positions coincide."""
    code = np.exp(-np.sum((keys_xyz - position_xyz) ** 2, axis=1) / (2.0 * width_m**2))
    return (code / np.linalg.norm(code)).astype(np.float32)


class OracleModel(DescriptorModel):
    """Knows each frame's true position (by the hash of its network input): a perfect place
    recognizer, to test everything downstream of the descriptor."""

    def __init__(self, sequence, keys_xyz: np.ndarray):
        super().__init__(64, 64, len(keys_xyz))
        self.dummy = torch.nn.Parameter(torch.zeros(1))
        self.keys_xyz = keys_xyz
        self.position_of = {
            input_key(image_input(sequence.load_image(i))): sequence.poses_gt.positions_xyz[i]
            for i in range(len(sequence))
        }

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        codes = [place_code(self.position_of[input_key(xi.numpy())], self.keys_xyz) for xi in x]
        return torch.from_numpy(np.stack(codes))


def input_key(array: np.ndarray) -> str:
    """The hash of a network input array (any shape): which frame it was made from."""
    return hashlib.sha1(np.ascontiguousarray(array, dtype=np.float32).tobytes()).hexdigest()
