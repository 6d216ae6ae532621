"""Place-recognition recall against a map database (the i3dLoc paper's metrics).

A query succeeds at ``N`` when any of its top-``N`` retrieved map keyframes lies within
``success_radius_m`` (3-D distance, 10 m in the paper) of the query's true position.
recall@1% uses ``N = max(1, round(1% of the database size))``. Candidates come from a
``Retriever`` (``retriever.py``), as in online localization: with ``range_query`` and
re-ranking on, the descriptor's top candidates are re-ranked by range NCC first
(``rerank.py``) — a step the paper's descriptor-only metric does not have.
"""

from __future__ import annotations

import numpy as np

from .config import RerankConfig
from .database import MapDatabase
from .retriever import Retriever

SUCCESS_RADIUS_M = 10.0


def top_percent_k(n_database: int, percent: float = 1.0) -> int:
    return max(1, int(round(n_database * percent / 100.0)))


def recall(
    retriever: Retriever,
    desc_query: np.ndarray,
    positions_query_xyz: np.ndarray,
    success_radius_m: float = SUCCESS_RADIUS_M,
    range_query: np.ndarray | None = None,
) -> dict[str, float]:
    """recall@1 and recall@1% (fractions in [0, 1]) of queries ``desc_query`` ``[Q, D]`` at
    true positions ``positions_query_xyz`` ``[Q, 3]`` (world, m), global retrieval.

    Re-ranked when the ``retriever`` re-ranks and ``range_query`` ``[Q, H, W]`` (the model's
    range predictions) is given.
    """
    if len(desc_query) == 0:
        return {"recall@1": float("nan"), "recall@1%": float("nan"), "n_queries": 0}
    k = top_percent_k(len(retriever.db))
    reranked = retriever.reranks and range_query is not None
    k_search = max(k, retriever.config.rerank.top_k) if reranked else max(k, 1)
    results = retriever.search_batch(desc_query, range_query, k=k_search)
    hits = np.zeros((len(results), 2), dtype=bool)
    for i, (res, pos) in enumerate(zip(results, positions_query_xyz)):
        near = np.linalg.norm(res.positions_xyz - pos, axis=1) <= success_radius_m
        hits[i] = near[:1].any(), near[:k].any()
    return {
        "recall@1": float(hits[:, 0].mean()),
        "recall@1%": float(hits[:, 1].mean()),
        "n_queries": int(len(results)),
        "top_percent_k": k,
    }


def can_rerank(
    db: MapDatabase, range_query: np.ndarray | None, rerank_config: RerankConfig | None
) -> bool:
    """Whether re-ranking applies: config enabled, range images on both sides, same size."""
    return (
        rerank_config is not None
        and rerank_config.enabled
        and range_query is not None
        and db.range_db is not None
        and db.range_db.shape[1:] == range_query.shape[1:]
    )
