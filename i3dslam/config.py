"""Typed configuration: pydantic models per stage, loaded from YAML presets in ``configs/``.

Each stage has its own preset folder (``configs/sim/<preset>.yaml``, later
``configs/train/...``). Unknown keys and invalid values are rejected at load time with a
``ConfigError`` that names the file and the key. Every run folder gets the resolved config
(``save_config``) so that a result can always be traced back to its settings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
WORLD_NAMES = ("campus", "largescale", "multistory")
WorldName = Literal["campus", "largescale", "multistory"]


class StrictModel(BaseModel):
    """Base of all config models: unknown keys are errors, values are immutable, and every
    float is finite (``.nan`` / ``.inf`` never reach a computation or a file)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# --------------------------------------------------------------------------- simulator


class CameraConfig(StrictModel):
    """Equirectangular 360-degree camera carried by a walking person."""

    width: int = Field(1024, ge=16, description="image width (px); height is width / 2")
    height: int = Field(512, ge=8)
    rate_hz: float = Field(10.0, gt=0)
    speed_mps: float = Field(1.2, gt=0, description="mean walking speed")
    eye_height_m: float = Field(1.6, gt=0)
    roll_pitch_jitter_deg: float = Field(2.0, ge=0, description="std of handheld roll/pitch")
    casual_yaw_deg: float = Field(15.0, ge=0, description="amplitude of looking around")
    lateral_offset_m: float = Field(1.0, ge=0, description="max sideways offset from the path")

    @model_validator(mode="after")
    def _two_to_one(self) -> CameraConfig:
        if self.width != 2 * self.height:
            raise ValueError(
                f"equirect images are 2:1, got width {self.width} height {self.height}"
            )
        return self


class LidarConfig(StrictModel):
    """VLP-16-like spinning LiDAR on the mapping traversal."""

    n_beams: int = Field(16, ge=1)
    min_elevation_deg: float = -15.0
    max_elevation_deg: float = 15.0
    azimuth_resolution_deg: float = Field(0.2, gt=0)
    min_range_m: float = Field(0.5, ge=0)
    max_range_m: float = Field(100.0, gt=0)
    range_noise_m: float = Field(0.03, ge=0)
    mount_height_m: float = Field(1.8, gt=0)
    scan_spacing_m: float = Field(1.0, gt=0, description="distance between accumulated scans")
    voxel_size_m: float = Field(0.1, gt=0, description="voxel size of map/map.pcd")


class TraversalPlan(StrictModel):
    """Conditions of the camera traversals of one world, by split (one traversal each)."""

    train: list[str]
    eval: list[str]
    first_index: int = Field(
        0,
        ge=0,
        description="traversal index (path, motion and render seeds) of the first traversal: "
        "another value gives new traversals of the same world and map",
    )


class WorldPreset(StrictModel):
    route_length_m: float = Field(gt=0)
    traversals: TraversalPlan


class SimConfig(StrictModel):
    """Everything ``i3dslam sim`` needs besides world name, seed and output folder."""

    camera: CameraConfig = CameraConfig()
    lidar: LidarConfig = LidarConfig()
    worlds: dict[WorldName, WorldPreset]
    max_frames_per_traversal: int | None = Field(None, ge=1, description="cut traversals short")
    workers: int = Field(2, ge=1, description="render processes")
    png_compression: int = Field(1, ge=0, le=9)


# --------------------------------------------------------------------------- loading

ConfigT = TypeVar("ConfigT", bound=StrictModel)


def preset_path(stage: str, name_or_path: str | Path) -> Path:
    """``configs/<stage>/<name>.yaml`` for a preset name, or the given path if it is a file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        return path
    return CONFIG_DIR / stage / f"{name_or_path}.yaml"


def available_presets(stage: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / stage).glob("*.yaml"))


def load_config(path: str | Path, model: type[ConfigT]) -> ConfigT:
    """Load and validate a YAML file as ``model``; errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({yaml_error_text(exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {validation_error_text(exc)}") from None


def yaml_error_text(exc: yaml.YAMLError) -> str:
    """One line for a YAML error: the problem and its line/column (PyYAML spans lines)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{problem}"


def validation_error_text(exc: ValidationError, flags: dict[str, str] | None = None) -> str:
    """``key: message`` of a pydantic error's first entry (``flags`` renames top-level keys,
    e.g. to the command-line option that set them), with the count of further entries."""
    err = exc.errors()[0]
    key = ".".join(str(p) for p in err["loc"]) or "<root>"
    key = (flags or {}).get(key, key)
    msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{key}: {msg}{more}"


def config_from_options(model: type[ConfigT], flags: dict[str, str], **values) -> ConfigT:
    """``model(**values)`` for values given on the command line; a bad one is a
    ``ConfigError`` naming its option (``flags``: field name -> option, e.g. ``--rerank-k``)."""
    try:
        return model(**values)
    except ValidationError as exc:
        raise ConfigError(validation_error_text(exc, flags)) from None


def load_preset(stage: str, name_or_path: str | Path, model: type[ConfigT]) -> ConfigT:
    path = preset_path(stage, name_or_path)
    if not path.is_file():
        names = ", ".join(available_presets(stage)) or "none"
        raise ConfigError(f"{path}: no {stage} preset '{name_or_path}' (available: {names})")
    return load_config(path, model)


def save_config(config: StrictModel, path: str | Path) -> Path:
    """Write the resolved config as YAML (loadable again with ``load_config``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False))
    return path


def reject_renamed_keys(data: object, renamed: dict[str, str]) -> object:
    """For a ``model_validator(mode="before")``: an old key in ``data`` is an error that names
    its new key (``renamed``: old -> new), never silently accepted nor silently dropped."""
    if isinstance(data, dict):
        for old, new in renamed.items():
            if old in data:
                raise ValueError(f"'{old}' was renamed: use {new}")
    return data
