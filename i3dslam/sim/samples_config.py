"""Typed configuration of training samples from many worlds (``configs/sim/general.yaml``).

Three disjoint sets of world seeds per world type: ``train`` (samples a general model is
trained on), ``val`` (the only worlds used to choose hyperparameters and epochs) and
``test`` (looked at once, for the final table). Train samples use each world type's
training conditions; val and test samples use its eval conditions, which no world type
trains on. Validation at load: splits disjoint, seeds of the shipped benchmarks (0, 1, 7)
kept out, conditions known and indoor/outdoor as the world, eval conditions unseen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from ..config import CameraConfig, LidarConfig, StrictModel, WorldName, load_config
from ..errors import ConfigError
from ..train.config import DataConfig
from .conditions import CONDITIONS
from .variety import VarietyConfig

Split = Literal["train", "val", "test"]
SPLITS: tuple[Split, ...] = ("train", "val", "test")
RESERVED_SEEDS = frozenset({0, 1, 7})  # the shipped checkpoint's and benchmarks' worlds


class WorldSamplesPlan(StrictModel):
    """Route and conditions of the sample traversals of one world type."""

    route_length_m: float = Field(gt=0, description="route of each generated world")
    train_conditions: list[str] = Field(min_length=1, description="conditions of train worlds")
    traversals_per_world: int = Field(
        4, ge=1, description="train worlds: this many distinct train conditions, drawn per seed"
    )
    eval_conditions: list[str] = Field(min_length=1, description="conditions of val/test worlds")


class SamplesConfig(StrictModel):
    """Everything ``simulate_samples`` needs besides world, seed and output path."""

    camera: CameraConfig = CameraConfig(width=384, height=192)
    lidar: LidarConfig = LidarConfig()
    data: DataConfig = DataConfig()
    variety: VarietyConfig = VarietyConfig()
    input_size: int = Field(64, ge=8, description="network input: images and ranges, square")
    threads: int = Field(1, ge=0, description="ray casting threads (0: all cores)")
    worlds: dict[WorldName, WorldSamplesPlan]
    seeds: dict[Split, dict[WorldName, list[int]]]

    @model_validator(mode="after")
    def _check(self) -> SamplesConfig:
        step_cols = self.camera.width * self.data.rotation_step_deg / 360.0
        if abs(step_cols - round(step_cols)) > 1e-9:
            raise ValueError(
                f"camera.width {self.camera.width}: a rotation step of "
                f"{self.data.rotation_step_deg} deg is not whole columns"
            )
        trained = {c for p in self.worlds.values() for c in p.train_conditions}
        for world, plan in self.worlds.items():
            for name in [*plan.train_conditions, *plan.eval_conditions]:
                if name not in CONDITIONS:
                    raise ValueError(f"worlds.{world}: unknown condition '{name}'")
                if CONDITIONS[name].indoor != (world == "multistory"):
                    raise ValueError(
                        f"worlds.{world}: condition '{name}' is for the other "
                        "kind of world (indoor/outdoor)"
                    )
            if seen := trained.intersection(plan.eval_conditions):
                raise ValueError(f"worlds.{world}: eval conditions {sorted(seen)} are trained on")
            if plan.traversals_per_world > len(plan.train_conditions):
                raise ValueError(
                    f"worlds.{world}: traversals_per_world exceeds the number of train conditions"
                )
        owner: dict[tuple[str, int], str] = {}
        for split, by_world in self.seeds.items():
            for world, seeds in by_world.items():
                if world not in self.worlds:
                    raise ValueError(f"seeds.{split}.{world}: no entry under worlds")
                if bad := RESERVED_SEEDS.intersection(seeds):
                    raise ValueError(
                        f"seeds.{split}.{world}: {sorted(bad)} are reserved "
                        "for the shipped benchmarks"
                    )
                for seed in seeds:
                    if (world, seed) in owner:
                        raise ValueError(
                            f"seeds: {world} seed {seed} is in both "
                            f"{owner[world, seed]} and {split}"
                        )
                    owner[world, seed] = split
        return self

    def split_of(self, world: str, seed: int) -> Split | None:
        """The split whose seeds hold ``seed`` of ``world`` (None: in no split)."""
        for split, by_world in self.seeds.items():
            if seed in by_world.get(world, []):
                return split
        return None

    def conditions(self, world: str, seed: int, split: Split) -> list[str]:
        """Conditions of the sample traversals of one world, in traversal order: val/test
        all eval conditions; train ``traversals_per_world`` train conditions drawn from the
        seed (so that different worlds see different combinations)."""
        plan = self.worlds[world]
        if split != "train":
            return list(plan.eval_conditions)
        rng = np.random.default_rng([seed, 0xC0D])
        pick = rng.choice(len(plan.train_conditions), plan.traversals_per_world, replace=False)
        return [plan.train_conditions[i] for i in pick]

    def worlds_of(
        self, split: Split, world_names: list[str] | None = None
    ) -> list[tuple[str, int]]:
        """``(world, seed)`` of a split, interleaved across world types (so that a run cut
        short still has every type)."""
        lists = [
            [(w, s) for s in seeds]
            for w, seeds in self.seeds.get(split, {}).items()
            if world_names is None or w in world_names
        ]
        out = []
        for i in range(max((len(x) for x in lists), default=0)):
            out.extend(x[i] for x in lists if i < len(x))
        return out


def load_samples_config(path: str | Path) -> SamplesConfig:
    """Load and validate ``path`` (e.g. ``configs/sim/general.yaml``)."""
    config = load_config(path, SamplesConfig)
    if not config.seeds:
        raise ConfigError(f"{path}: seeds: no seed splits")
    return config
