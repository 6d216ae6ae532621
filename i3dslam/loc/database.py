"""The map database: descriptors of range projections at map keyframes, searchable by FAISS.

``desc_db`` are L2-normalized, so the inner product ranks like the Euclidean distance
(``d^2 = 2 - 2 <a, b>``). Queries run in two modes: *global* (the whole map, when no position
estimate exists yet) and *gated* (only keyframes within ``radius_m`` of an initial position,
the i3dLoc method's "initial position"). Saved as one ``.npz`` file; the FAISS index is
rebuilt on load (exact inner-product search: cheap at map scale and bit-reproducible).
Optionally the database keeps each keyframe's range projection ``range_db`` ``[N, H, W]``
(the descriptor model's normalized input, float16) for re-ranking (``rerank.py``); databases
written without it still load, and are then searched by descriptor alone.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..errors import DataError

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Retrieval:
    """Top-k candidates of one query, best first: map keyframe ``indices`` ``[k]``, their
    ``positions_xyz`` ``[k, 3]`` (world, m) and descriptor ``distances`` ``[k]``.

    After re-ranking (``rerank.rerank``) the order is that of ``scores`` ``[k]`` (lower is
    better), with each candidate's range-image ``range_ncc`` ``[k]`` and yaw ``shift_cols``
    ``[k]``; otherwise these are None and the order is that of ``distances``.
    """

    indices: np.ndarray
    positions_xyz: np.ndarray
    distances: np.ndarray
    scores: np.ndarray | None = None
    range_ncc: np.ndarray | None = None
    shift_cols: np.ndarray | None = None

    @property
    def ranking(self) -> np.ndarray:
        """What the order is by: ``scores`` if re-ranked, else ``distances`` ``[k]``."""
        return self.distances if self.scores is None else self.scores

    @property
    def margin(self) -> float:
        """Ranking gap between the first and second candidate (inf with one candidate)."""
        return float(self.ranking[1] - self.ranking[0]) if len(self.ranking) > 1 else np.inf


class MapDatabase:
    """Descriptors ``desc_db`` ``[N, D]`` of map keyframes at poses ``T_world_key``
    ``[N, 4, 4]``, optionally their range projections ``range_db`` ``[N, H, W]``; ``meta``
    holds how they were made (model, checkpoint, max range...)."""

    def __init__(
        self,
        desc_db: np.ndarray,
        T_world_key: np.ndarray,
        meta: dict | None = None,
        range_db: np.ndarray | None = None,
    ):
        import faiss

        desc_db = np.ascontiguousarray(desc_db, dtype=np.float32)
        if desc_db.ndim != 2 or len(desc_db) == 0:
            raise DataError(
                f"map database needs descriptors [N, D] with N > 0, got {desc_db.shape}"
            )
        if len(T_world_key) != len(desc_db):
            raise DataError(f"{len(desc_db)} descriptors but {len(T_world_key)} keyframe poses")
        _check_finite(desc_db, "descriptors")
        _check_finite(np.asarray(T_world_key, dtype=np.float64), "keyframe poses")
        if range_db is not None:
            range_db = np.asarray(range_db, dtype=np.float16)
            if range_db.ndim != 3 or len(range_db) != len(desc_db):
                raise DataError(
                    f"{len(desc_db)} descriptors but range images of shape {range_db.shape} "
                    "(expected [N, H, W])"
                )
        self.range_db = range_db
        self.desc_db = desc_db
        self.T_world_key = np.asarray(T_world_key, dtype=np.float64)
        self.meta = dict(meta or {})
        self.source: Path | None = None  # the file it was loaded from
        self._index = faiss.IndexFlatIP(desc_db.shape[1])
        self._index.add(desc_db)
        self._tree = cKDTree(self.positions_xyz[:, :2])

    def __len__(self) -> int:
        return len(self.desc_db)

    @property
    def positions_xyz(self) -> np.ndarray:
        return self.T_world_key[:, :3, 3]

    def query(
        self,
        desc: np.ndarray,
        k: int = 1,
        center_xyz: np.ndarray | None = None,
        radius_m: float | None = None,
    ) -> Retrieval:
        """Top-``k`` map keyframes for one descriptor ``desc`` ``[D]``.

        With ``center_xyz`` and ``radius_m`` only keyframes within ``radius_m`` (horizontal
        distance) are candidates; if none is, the result is empty.
        """
        return self.query_batch(desc[None], k, center_xyz, radius_m)[0]

    def query_batch(
        self,
        desc: np.ndarray,
        k: int = 1,
        center_xyz: np.ndarray | None = None,
        radius_m: float | None = None,
    ) -> list[Retrieval]:
        """As ``query`` for ``desc`` ``[Q, D]``, gate ``center_xyz`` is ``[3]`` or ``[Q, 3]``."""
        desc = np.ascontiguousarray(desc, dtype=np.float32).reshape(-1, self.desc_db.shape[1])
        if center_xyz is None or radius_m is None:
            sims, idx = self._index.search(desc, min(k, len(self)))
            return [self._result(i, s) for i, s in zip(idx, sims)]
        centers = np.broadcast_to(np.asarray(center_xyz, dtype=np.float64), (len(desc), 3))
        out = []
        for q, c in zip(desc, centers):
            cand = np.asarray(self._tree.query_ball_point(c[:2], radius_m), dtype=np.int64)
            sims = self.desc_db[cand] @ q
            order = np.argsort(-sims, kind="stable")[:k]
            out.append(self._result(cand[order], sims[order]))
        return out

    def _result(self, idx: np.ndarray, sims: np.ndarray) -> Retrieval:
        idx = np.asarray(idx, dtype=np.int64)
        keep = idx >= 0
        idx, sims = idx[keep], np.asarray(sims, dtype=np.float64)[keep]
        dist = np.sqrt(np.maximum(2.0 - 2.0 * sims, 0.0))
        return Retrieval(idx, self.positions_xyz[idx], dist)

    # ------------------------------------------------------------------ files

    def save(self, path: str | Path) -> Path:
        import json

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        meta = json.dumps({"format_version": FORMAT_VERSION, **self.meta})
        ranges = {} if self.range_db is None else {"range_db": self.range_db}
        try:
            np.savez(
                tmp,
                desc_db=self.desc_db,
                T_world_key=self.T_world_key,
                meta=np.array(meta),
                **ranges,
            )
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)  # no orphan when the write or the rename failed
        return path

    @staticmethod
    def load(path: str | Path) -> MapDatabase:
        import json
        import zipfile

        path = Path(path)
        if not path.is_file():
            raise DataError(f"{path}: map database not found")
        try:
            with np.load(path, allow_pickle=False) as data:
                desc, T, meta = data["desc_db"], data["T_world_key"], json.loads(str(data["meta"]))
                range_db = data["range_db"] if "range_db" in data.files else None
        except EOFError:
            raise DataError(f"{path}: not a readable map database (empty file)") from None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
            raise DataError(f"{path}: not a readable map database ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
            version = meta.get("format_version") if isinstance(meta, dict) else None
            raise DataError(f"{path}: map database format {version} (expected {FORMAT_VERSION})")
        try:
            database = MapDatabase(desc, T, meta, range_db)
        except DataError as exc:
            raise DataError(f"{path}: {exc}") from None
        database.source = path
        return database

    def check_checkpoint(self, ckpt: str | Path, allow_other: bool = False) -> None:
        """Compare the checkpoint the database was built with (``meta['ckpt_sha256']``, or
        the file at ``meta['ckpt']``) with ``ckpt``, the one in use: a ``DataError`` when
        they differ, a warning instead with ``allow_other``; silent when nothing is known."""
        recorded = self.meta.get("ckpt_sha256")
        recorded_path = self.meta.get("ckpt")
        if recorded is None and recorded_path and Path(recorded_path).is_file():
            recorded = checkpoint_fingerprint(recorded_path)
        if recorded is None or recorded == checkpoint_fingerprint(ckpt):
            return
        where = self.source or "map database"
        message = (
            f"{where}: built with checkpoint {recorded_path} (sha256 {recorded[:12]}), "
            f"not with {ckpt}"
        )
        if not allow_other:
            raise DataError(f"{message} (pass --allow-other-ckpt to use it anyway)")
        logger.warning("%s; used anyway (--allow-other-ckpt)", message)


def checkpoint_fingerprint(path: str | Path) -> str:
    """SHA-256 (hex) of a checkpoint file: what ``meta['ckpt_sha256']`` records."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _check_finite(values: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(values).reshape(len(values), -1).all(axis=1)
    if bad.any():
        raise DataError(
            f"{bad.sum()} of {len(values)} map keyframes have non-finite {what} "
            f"(first: keyframe {int(np.flatnonzero(bad)[0])})"
        )
