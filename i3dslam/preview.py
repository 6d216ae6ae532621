"""Preview sheet of a dataset: one place under every condition beside its map projection.

The anchor is a frame of the first traversal; every other traversal contributes its frame
nearest to the anchor's position, turned (a circular column shift) to the anchor's heading
so that the same structure lines up. The last tiles are range projections of the offline
map at the anchor pose: the 64x64 network input and a finer one for people.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .dataset import Dataset
from .errors import DataError
from .geometry import yaw_of_R_world_cam
from .projection import range_projection, roll_equirect

TILE_W, TILE_H = 384, 192
LABEL_H = 22
PREVIEW_MAX_RANGE_M = 30.0


def colorize_range(range_m: np.ndarray, max_range_m: float) -> np.ndarray:
    """Range image ``[H, W]`` (0 = empty) -> ``[H, W, 3]`` uint8 RGB, near = warm, empty black."""
    scaled = np.clip(1.0 - range_m / max_range_m, 0.0, 1.0)
    rgb = cv2.cvtColor(
        cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB
    )
    rgb[range_m <= 0] = 0
    return rgb


def _tile(rgb: np.ndarray, label: str) -> np.ndarray:
    body = cv2.resize(rgb, (TILE_W, TILE_H), interpolation=cv2.INTER_AREA)
    if rgb.shape[0] < TILE_H:  # upscale small range images without blurring them
        body = cv2.resize(rgb, (TILE_W, TILE_H), interpolation=cv2.INTER_NEAREST)
    tile = np.zeros((TILE_H + LABEL_H, TILE_W, 3), np.uint8)
    tile[LABEL_H:] = body
    cv2.putText(
        tile, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
    )
    return tile


def preview_sheet(dataset: Dataset, frame: int | None = None, columns: int = 3) -> np.ndarray:
    """The sheet as ``[H, W, 3]`` uint8 RGB."""
    sequences = [s for s in [*dataset.split("train"), *dataset.split("eval")] if s.poses_gt]
    anchor_seq = sequences[0]
    index = len(anchor_seq) // 2 if frame is None else frame
    if not 0 <= index < len(anchor_seq):
        raise DataError(f"{anchor_seq.root}: frame {index} out of range (0..{len(anchor_seq) - 1})")
    T_anchor = anchor_seq.poses_gt.T_world_cam[index]
    yaw_anchor = yaw_of_R_world_cam(T_anchor)

    tiles = []
    for seq in sequences:
        dist = np.linalg.norm(seq.poses_gt.positions_xyz - T_anchor[:3, 3], axis=1)
        nearest = int(np.argmin(dist))
        yaw_seq = yaw_of_R_world_cam(seq.poses_gt.T_world_cam[nearest])
        image = roll_equirect(seq.load_image(nearest), yaw_anchor - yaw_seq)
        label = f"{seq.meta.condition} | {seq.name[:8]} #{nearest} | {dist[nearest]:.1f} m away"
        tiles.append(_tile(image, label))

    points = dataset.map_points()
    for h, w, what in ((64, 64, "network input"), (256, 512, "fine")):
        range_m = range_projection(points, T_anchor, PREVIEW_MAX_RANGE_M, height=h, width=w)
        label = f"map range {w}x{h} ({what})"
        tiles.append(_tile(colorize_range(range_m, PREVIEW_MAX_RANGE_M), label))

    rows = -(-len(tiles) // columns)
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (rows * columns - len(tiles))
    return np.vstack([np.hstack(tiles[r * columns : (r + 1) * columns]) for r in range(rows)])


def write_preview(
    dataset_dir: str | Path, out_png: str | Path | None = None, frame: int | None = None
) -> Path:
    """Validate ``dataset_dir``, write its preview sheet (default ``DATASET/preview.png``)."""
    dataset = Dataset.open(dataset_dir)
    out_png = Path(out_png) if out_png else Path(dataset_dir) / "preview.png"
    out_png.parent.mkdir(parents=True, exist_ok=True)
    sheet = preview_sheet(dataset, frame)
    if not cv2.imwrite(str(out_png), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise DataError(f"{out_png}: could not write the preview image")
    return out_png
