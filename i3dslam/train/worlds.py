"""Training samples from several sources: dataset folders and procedural worlds' ``.npz``.

``--data`` may name a dataset folder (its train traversals, through the sample cache of
``tuples.py``), a world file ``<world>.npz`` (the arrays of ``TrainingSamples.save`` plus a
``meta`` json: world type, seed, split) or a folder of such files. ``gather_samples``
concatenates them with one ``world_index`` per source (a single dataset folder is world 0):

    images [S, R, 3, N, N] uint8 and ranges [S, R, 1, N, N] float16 of each world file are
    memory-mapped (``np.savez`` stores members uncompressed) and copied once into
    preallocated arrays (never expanded to float32: tens of worlds x ~1000 samples x 12
    rotations is a few GB, held once); sequence indices are made unique over the worlds; condition
    labels are re-indexed into the sorted union of the worlds' condition names.

A world file whose ``meta`` says it belongs to the ``test`` split is refused: test worlds
must never reach training.
"""

from __future__ import annotations

import hashlib
import json
import logging
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import DataError
from .tuples import TrainingSamples, samples_from_arrays

logger = logging.getLogger(__name__)


def is_dataset_folder(path: Path) -> bool:
    return (path / "splits.yaml").is_file()


def world_files(path: Path) -> list[Path]:
    """The world ``.npz`` files that ``path`` names (itself, or those of its folder)."""
    if not path.exists():
        raise DataError(f"{path}: dataset folder not found")
    if path.is_file() and path.suffix == ".npz":
        return [path]
    if path.is_dir():
        files = sorted(p for p in path.glob("*.npz") if not p.name.endswith(".tmp.npz"))
        if files:
            return files
    raise DataError(f"{path}: neither a dataset folder (splits.yaml) nor world .npz files")


def mmap_member(path: Path, name: str) -> np.ndarray | None:
    """Array ``name`` of the ``.npz`` at ``path`` as a read-only memory map (None when the
    member is compressed: ``np.savez_compressed``)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(name + ".npy")
    if info.compress_type != zipfile.ZIP_STORED:
        return None
    with open(path, "rb") as fp:
        fp.seek(info.header_offset)
        n_name, n_extra = struct.unpack("<HH", fp.read(30)[26:30])  # the local file header
        fp.seek(info.header_offset + 30 + n_name + n_extra)
        version = np.lib.format.read_magic(fp)
        read = (
            np.lib.format.read_array_header_1_0
            if version == (1, 0)
            else np.lib.format.read_array_header_2_0
        )
        shape, fortran, dtype = read(fp)
        offset = fp.tell()
    return np.memmap(path, dtype, "r", offset, shape, "F" if fortran else "C")


def read_world(path: Path, allow_test: bool = False) -> tuple[TrainingSamples, dict]:
    """One world file -> its samples (world 0; images and ranges memory-mapped) and its
    ``meta`` dict (``{}`` if none). A test-split world is refused unless ``allow_test``
    (evaluation only: ``eval/bench_general.py``)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(str(f["meta"])) if "meta" in f else {}
            big = {k: mmap_member(path, k) for k in ("images", "ranges")}
            arrays = {k: (f[k] if big.get(k) is None else big[k]) for k in f.files}
            samples = samples_from_arrays(arrays)
    except (OSError, ValueError, KeyError, json.JSONDecodeError, zipfile.BadZipFile) as exc:
        raise DataError(f"{path}: not a training-samples file ({exc})") from None
    if meta.get("split") == "test" and not allow_test:
        raise DataError(f"{path}: a test-split world; test worlds must never reach training")
    return samples, meta


def world_file_key(path: Path) -> str:
    """What a world file's samples are (its own ``key`` array, name and size)."""
    with np.load(path, allow_pickle=False) as f:
        key = str(f["key"]) if "key" in f else ""
    return f"{path.name}|{path.stat().st_size}|{key}"


def concat_samples(parts: list[TrainingSamples], names: list[str]) -> TrainingSamples:
    """One ``TrainingSamples`` of ``parts``, part ``k`` as world ``k`` named ``names[k]``."""
    first = parts[0]
    for p, name in zip(parts, names):
        if p.images.shape[1:] != first.images.shape[1:] or not np.array_equal(
            p.rotations_deg, first.rotations_deg
        ):
            raise DataError(
                f"{name}: samples of shape {p.images.shape[1:]} and rotations "
                f"{p.rotations_deg.tolist()} do not match {names[0]}'s"
            )
    S = sum(len(p) for p in parts)
    images = np.empty((S, *first.images.shape[1:]), first.images.dtype)
    ranges = np.empty((S, *first.ranges.shape[1:]), first.ranges.dtype)
    conditions = sorted({c for p in parts for c in p.condition_names})
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("xyz", "seq", "frame", "cond", "world")}
    seq_names: list[str] = []
    start = 0
    for k, (p, name) in enumerate(zip(parts, names)):
        n = len(p)
        images[start : start + n], ranges[start : start + n] = p.images, p.ranges
        remap = np.asarray([conditions.index(c) for c in p.condition_names], np.int64)
        cols["xyz"].append(p.positions_xyz)
        cols["seq"].append(p.sequence_index + len(seq_names))
        cols["frame"].append(p.frame_index)
        cols["cond"].append(remap[p.condition])
        cols["world"].append(np.full(n, k, np.int64))
        seq_names += [f"{name}/{s}" if len(parts) > 1 else s for s in p.sequence_names]
        start += n
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    return TrainingSamples(
        images,
        ranges,
        cat["xyz"],
        cat["seq"],
        cat["frame"],
        cat["cond"],
        seq_names,
        conditions,
        first.rotations_deg,
        cat["world"],
        list(names),
    )


def gather_samples(
    sources: list[Path],
    load_dataset: Callable[[Path], tuple[TrainingSamples, str]],
    allow_test: bool = False,
) -> tuple[TrainingSamples, str, list[dict]]:
    """All samples of ``sources`` (dataset folders and world files / folders of them).

    Args:
        load_dataset: a dataset folder -> its (cached) samples and their cache key.
        allow_test: accept test-split worlds (evaluation; training never passes it).
    Returns:
        the concatenated samples, a key of all of them (for the resumable state) and the
        ``meta`` of each world (``{"dataset": path}`` for a dataset folder).
    """
    parts, names, keys, metas = [], [], [], []
    for source in sources:
        source = Path(source)
        if is_dataset_folder(source):
            samples, key = load_dataset(source)
            parts.append(samples)
            names.append(source.resolve().name)
            keys.append(key)
            metas.append({"dataset": str(source)})
            continue
        for path in world_files(source):
            samples, meta = read_world(path, allow_test)
            parts.append(samples)
            names.append(path.stem)
            keys.append(world_file_key(path))
            metas.append(meta)
    if len(set(names)) < len(names):
        raise DataError(f"the same world appears twice in --data: {sorted(names)}")
    samples = parts[0] if len(parts) == 1 else concat_samples(parts, names)
    if len(parts) == 1 and not is_dataset_folder(Path(sources[0])):
        samples.world_names = names
    if len(parts) > 1:
        logger.info("%d training samples from %d worlds", len(samples), len(parts))
    key = hashlib.sha256("|".join(keys).encode()).hexdigest()[:16] if len(keys) > 1 else keys[0]
    return samples, key, metas


def synthetic_world(
    n: int, traversals: int, size: int = 64, n_rotations: int = 12, seed: int = 0
) -> TrainingSamples:
    """Random samples for benchmarks and tests: ``traversals`` parallel traversals of a
    straight street, ``n`` samples in all, 1 m apart along it (0.3 m between traversals),
    random images and ranges, 4 conditions."""
    rng = np.random.default_rng(seed)
    per = -(-n // traversals)
    seq = np.repeat(np.arange(traversals), per)[:n]
    along = np.tile(np.arange(per, dtype=np.float64), traversals)[:n]
    xyz = np.stack([along, 0.3 * seq, np.zeros(n)], axis=1)
    R = n_rotations
    return TrainingSamples(
        images=rng.integers(0, 256, (n, R, 3, size, size), dtype=np.uint8),
        ranges=rng.uniform(0, 1, (n, R, 1, size, size)).astype(np.float16),
        positions_xyz=xyz,
        sequence_index=seq.astype(np.int64),
        frame_index=np.arange(n, dtype=np.int64),
        condition=(seq % 4).astype(np.int64),
        sequence_names=[f"t{k}" for k in range(traversals)],
        condition_names=["a", "b", "c", "d"],
        rotations_deg=np.arange(R) * 360.0 / R,
    )
