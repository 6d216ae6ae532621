"""Where an importer writes: a new or existing dataset folder, one new sequence in it.

An imported traversal joins the ``eval`` split (a recording is something to localize, not
to train on); an existing sequence of the same name is replaced only with ``overwrite``.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml

from ..dataset import CameraMeta, DatasetWriter, SequenceMeta, SequenceWriter, Splits, read_yaml
from ..errors import DataError

EQUIRECT_ASPECT = 2.0


def check_equirect(source: Path, width: int, height: int) -> None:
    """Equirectangular frames are twice as wide as high; anything else -> ``DataError``."""
    if width != EQUIRECT_ASPECT * height:
        raise DataError(
            f"{source}: frames are {width}x{height}, not a 2:1 equirectangular 360-degree image"
        )


# a dual-fisheye frame (two image circles side by side: Insta360 .insv, the Insta360 ROS
# driver's default topic, Theta's raw mode) is 2:1 too, but black outside its circles
_FISHEYE_CORNER_MAX = 12  # brightest corner pixel still "black" after lossy coding
_FISHEYE_CENTRE_MIN = 24.0  # the circles' centres must show an image


def check_not_dual_fisheye(source: Path, rgb: np.ndarray) -> None:
    """Refuse a 2:1 frame ``[H, W, 3]`` that is black outside two inscribed circles (the six
    half-frame corners and the diagonals at 0.6 H from each half's centre, latitudes beyond
    +-76 degrees if it were equirectangular) while both circles' centres are not."""
    h, w = rgb.shape[:2]
    p = max(1, h // 32)
    d = int(0.424 * h)  # 0.6 H along a diagonal: outside a circle of radius H / 2
    spots = [(r, c) for r in (0, h - p) for c in (0, w // 2 - p, w // 2, w - p)]
    spots += [
        (h // 2 + sr * d - p // 2, cx + sc * d - p // 2)
        for cx in (w // 4, 3 * w // 4)
        for sr in (-1, 1)
        for sc in (-1, 1)
    ]
    dark = max(int(rgb[r : r + p, c : c + p].max()) for r, c in spots)
    lit = min(
        float(rgb[h // 2 - p : h // 2 + p, c - p : c + p].mean()) for c in (w // 4, 3 * w // 4)
    )
    if dark <= _FISHEYE_CORNER_MAX and lit >= _FISHEYE_CENTRE_MIN:
        raise DataError(
            f"{source}: frames look dual-fisheye (two image circles on black), not "
            "equirectangular: stitch them first (the camera's app, or ffmpeg's "
            "v360=dfisheye:equirect filter)"
        )


def rate_hz_of(t_sec: np.ndarray) -> float:
    """Median frame rate of times ``[N]`` (1 Hz for a single frame)."""
    dt = np.diff(np.asarray(t_sec, dtype=np.float64))
    return float(1.0 / np.median(dt)) if len(dt) else 1.0


def sequence_meta(
    source: str, width: int, height: int, t_sec: np.ndarray, notes: dict
) -> SequenceMeta:
    camera = CameraMeta(width=width, height=height, rate_hz=rate_hz_of(t_sec))
    return SequenceMeta(
        world="recorded", condition="unknown", camera=camera, source=source, notes=notes
    )


@contextmanager
def new_sequence(out_dir: Path, name: str, overwrite: bool) -> Iterator[SequenceWriter]:
    """A writer for sequence ``name`` of dataset ``out_dir`` (created when needed).

    Its metadata is filled in by the importer once the first frame is known. A failed
    import leaves nothing behind; a finished one joins the eval split.
    """
    out_dir = Path(out_dir)
    seq_dir = out_dir / "sequences" / name
    if seq_dir.exists():
        if not overwrite:
            raise DataError(f"{seq_dir}: sequence exists already (pass --overwrite to replace)")
        shutil.rmtree(seq_dir)
    DatasetWriter(out_dir)
    placeholder = SequenceMeta(
        world="recorded", condition="unknown", camera=CameraMeta(width=2, height=1, rate_hz=1.0)
    )
    try:
        yield SequenceWriter(seq_dir, placeholder)
    except BaseException:
        shutil.rmtree(seq_dir, ignore_errors=True)
        raise
    add_to_eval_split(out_dir, name)


def add_to_eval_split(out_dir: Path, name: str) -> Path:
    """Add ``name`` to ``splits.yaml``'s eval list (creating the file)."""
    path = Path(out_dir) / "splits.yaml"
    splits = read_yaml(path, Splits) if path.is_file() else Splits(train=[], eval=[])
    if name in splits.train:
        raise DataError(f"{path}: '{name}' is a train sequence; import it under another name")
    eval_names = splits.eval if name in splits.eval else [*splits.eval, name]
    text = yaml.safe_dump({"train": splits.train, "eval": eval_names}, sort_keys=False)
    path.write_text(text)
    return path
