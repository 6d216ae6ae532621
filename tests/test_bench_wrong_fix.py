"""``eval/wrong_fix.py``: the injected wrong first fix is one consistent wrong place."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from i3dslam.geometry import rotation_about_z, wrap_angle_rad, yaw_of_R_world_cam
from i3dslam.loc.config import RetrievalConfig
from i3dslam.loc.database import MapDatabase
from i3dslam.models.base import DescriptorModel

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "eval"))
from wrong_fix import WrongFirstFix, image_key  # noqa: E402


class ConstantModel(DescriptorModel):
    """One descriptor for every image: the real queries after the injected ones."""

    def __init__(self):
        super().__init__(8, 8, 4)
        self.dummy = torch.nn.Parameter(torch.zeros(1))

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(len(x), 4)


def _frames(n: int = 6) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``n`` distinct images and their true poses 1 m apart along x, a level camera (optical
    axis along world +x) turning 5 deg each."""
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (8, 16, 3), dtype=np.uint8) for _ in range(n)]
    R_world_level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    poses = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = rotation_about_z(np.radians(5.0 * i)) @ R_world_level
        T[:3, 3] = [float(i), 0.0, 1.6]
        poses.append(T)
    return images, poses


def test_the_first_answers_are_one_rigidly_moved_place_then_real_ones():
    images, poses = _frames()
    T_world_key = np.tile(np.eye(4), (30, 1, 1))
    T_world_key[:, 0, 3] = 5.0 * np.arange(30)  # a 145 m street of map keyframes
    desc = np.tile(np.array([[1.0, 0.0, 0.0, 0.0]], np.float32), (30, 1))
    db = MapDatabase(desc, T_world_key)
    truth_of = {image_key(im): T for im, T in zip(images, poses)}
    retriever = WrongFirstFix(
        db, ConstantModel().eval(), RetrievalConfig(), truth_of, 40.0, np.random.default_rng(1)
    )
    priors = []
    for image in images:
        d, r = retriever.describe(image)
        priors.append(retriever.query(d, r, None).prior)
    wrong, real = priors[:3], priors[3:]
    assert retriever.n_injected == 3
    assert np.linalg.norm(wrong[0].position_world_m[:2] - poses[0][:3, 3][:2]) >= 40.0
    assert any(np.allclose(wrong[0].position_world_m, k) for k in T_world_key[:, :3, 3])
    # one rigid move: distances and yaw differences between the wrong priors are the truth's
    for a, b in [(0, 1), (1, 2), (0, 2)]:
        d_wrong = np.linalg.norm(wrong[a].position_world_m - wrong[b].position_world_m)
        assert d_wrong == pytest.approx(abs(a - b), abs=1e-9)
        turn = wrap_angle_rad(wrong[b].yaw_world_rad - wrong[a].yaw_world_rad)
        assert turn == pytest.approx(np.radians(5.0 * (b - a)), abs=1e-9)
    assert yaw_of_R_world_cam(poses[1][:3, :3]) == pytest.approx(np.radians(5.0))
    assert all(p.key_index is None and p.sigma_m == 1.0 for p in wrong)
    assert all(p.key_index is not None for p in real)  # the database's own answers
