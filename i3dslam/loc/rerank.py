"""Re-ranking of retrieved map keyframes by comparing range images in the LiDAR domain.

The i3dLoc transfer turns a camera image into a range prediction ``y_hat``; the map database
keeps the range projection ``y`` of every keyframe. The global descriptor ranks the whole map;
for its top-K candidates this module looks again, at the images themselves: the normalized
cross-correlation (NCC) of ``y_hat`` with ``y``, maximized over the yaw (a circular shift of
the equirect columns), is a geometric check the pooled descriptor cannot make (where along the
horizon each structure is). Candidates are re-ordered by

    score = d_descriptor - weight * NCC_max        (lower is better)

The column shift of the best NCC is the yaw of the query relative to the keyframe, quantized
to ``2 pi / W``. All shifts come at once from FFTs along the longitude: O(K H W log W).
``refine_yaw`` sharpens the best candidate's shift to a fraction of a column: the
correlation is band-limited, so zero-padding its spectrum interpolates it exactly on a finer
grid, and a parabola through the finest peak gives the shift and, from its curvature and
height, an uncertainty (``YawFit``). The curvature only says how sharp the best peak is, not
whether it is the right one: a place whose structure repeats around the horizon (or a
predicted range image that blurs it) has a second peak of nearly the same height far away.
``YawFit.peak_gap`` -- the best NCC minus the best other local maximum at least
``separation_cols`` away -- measures that ambiguity (``retriever.prior_yaw`` refuses a yaw
whose gap is small).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .database import Retrieval


@dataclass(frozen=True)
class YawFit:
    """Sub-column yaw of a query against one candidate: ``np.roll(candidate, shift_cols,
    axis=1)`` (fractional) best matches the query with correlation ``ncc``; ``curvature``
    is ``-d2 NCC / d shift^2`` at the peak (per column^2) and ``sigma_cols`` the shift at
    which the NCC falls by its own shortfall ``1 - ncc``: ``sqrt((1 - ncc) / curvature)``.
    ``peak_gap``: ``ncc`` minus the highest other local maximum of the NCC over shifts at
    least ``separation_cols`` away (small: another yaw matches about as well); ``runner_up``:
    that maximum refined the same way (its own ``peak_gap`` <= 0, no runner-up of its own)."""

    shift_cols: float
    ncc: float
    curvature: float
    sigma_cols: float
    peak_gap: float
    runner_up: YawFit | None = None


def yaw_ncc(range_query: np.ndarray, range_candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NCC of one range image with each candidate, maximized over circular column shifts.

    Args:
        range_query: ``[H, W]`` range image (any consistent unit; 0 = no return).
        range_candidates: ``[K, H, W]`` range images of the candidates.
    Returns:
        ``(ncc [K], shift_cols [K])``: the best NCC in [-1, 1] and the shift ``s`` with
        ``np.roll(range_candidates[k], s, axis=1)`` best matching ``range_query``.
        A constant image (no structure) has NCC 0.
    """
    spectrum, n_pixels = _cross_spectrum(range_query, range_candidates)
    width = np.shape(range_query)[1]
    corr = np.fft.irfft(spectrum, n=width, axis=1) / n_pixels  # [K, W]: per shift
    shift_cols = corr.argmax(axis=1)
    return corr[np.arange(len(corr)), shift_cols], shift_cols


def refine_yaw(
    range_query: np.ndarray,
    range_candidate: np.ndarray,
    upsample: int = 16,
    separation_cols: float | None = None,
) -> YawFit:
    """The circular column shift of ``range_candidate`` ``[H, W]`` best matching
    ``range_query`` ``[H, W]`` to a fraction of a column (see ``YawFit``): the NCC over
    shifts interpolated ``upsample`` times finer (spectrum zero-padded), then a parabola
    through its peak; the peak gap to other maxima ``separation_cols`` (default ``W / 12``:
    30 degrees) or more away."""
    spectrum, n_pixels = _cross_spectrum(range_query, np.asarray(range_candidate)[None])
    width = np.shape(range_query)[1]
    if width % 2 == 0:  # the Nyquist term splits evenly between +-W/2 on the finer grid
        spectrum[:, -1] *= 0.5
    corr = np.fft.irfft(spectrum[0], n=width * upsample) * upsample / n_pixels  # [W * upsample]
    m = int(corr.argmax())
    separation = width / 12.0 if separation_cols is None else separation_cols
    other = _other_peak(corr, m, separation * upsample)
    best = _peak_fit(corr, m, upsample, width)
    if other is None:
        return replace(best, peak_gap=float(corr[m] - _far_max(corr, m, separation * upsample)))
    runner_up = replace(
        _peak_fit(corr, other, upsample, width), peak_gap=float(corr[other] - corr[m])
    )
    return replace(best, peak_gap=float(corr[m] - corr[other]), runner_up=runner_up)


def _peak_fit(corr: np.ndarray, m: int, upsample: int, width: int) -> YawFit:
    """The parabola through the fine NCC ``corr`` ``[W * upsample]`` at its local maximum
    ``m``: shift (columns), NCC, curvature and sigma (``peak_gap`` left 0)."""
    n_fine = len(corr)
    left, peak, right = corr[m - 1], corr[m], corr[(m + 1) % n_fine]
    second = left - 2.0 * peak + right  # per fine step^2, negative at a maximum
    delta = 0.5 * (left - right) / second if second < 0 else 0.0
    ncc = float(peak - 0.25 * (left - right) * delta)
    curvature = max(-second * upsample**2, 1e-12)  # per column^2
    shift = float(np.mod((m + delta) / upsample + 0.5 * width, width) - 0.5 * width)
    sigma_cols = float(np.sqrt(max(1.0 - ncc, 1e-6) / curvature))
    return YawFit(shift, float(np.clip(ncc, -1.0, 1.0)), float(curvature), sigma_cols, 0.0)


def _far_mask(n: int, m: int, separation: float) -> np.ndarray:
    """``[n]``: the circular indices at least ``separation`` steps from ``m``."""
    offset = np.abs((np.arange(n) - m + n // 2) % n - n // 2)
    return offset >= separation


def _other_peak(corr: np.ndarray, m: int, separation: float) -> int | None:
    """Index of the highest local maximum of the circular ``corr`` ``[n]`` at least
    ``separation`` steps from index ``m`` (None when there is none)."""
    far = _far_mask(len(corr), m, separation)
    local_max = far & (corr >= np.roll(corr, 1)) & (corr >= np.roll(corr, -1))
    if not local_max.any():
        return None
    return int(np.flatnonzero(local_max)[corr[local_max].argmax()])


def _far_max(corr: np.ndarray, m: int, separation: float) -> float:
    """Highest value of ``corr`` at least ``separation`` steps from ``m`` (its minimum when
    no index is that far): the other peak's height where it has no local maximum."""
    far = _far_mask(len(corr), m, separation)
    return float(corr[far].max() if far.any() else corr.min())


def _cross_spectrum(range_query: np.ndarray, range_candidates: np.ndarray):
    """Row-summed cross spectrum ``[K, W // 2 + 1]`` of the standardized query ``[H, W]``
    with each standardized candidate ``[K, H, W]``, and the pixel count ``H * W``."""
    q = np.asarray(range_query, dtype=np.float64)
    c = np.asarray(range_candidates, dtype=np.float64)
    if q.ndim != 2 or c.ndim != 3 or c.shape[1:] != q.shape:
        raise ValueError(
            f"expected range_query [H, W] and range_candidates [K, H, W], got "
            f"{list(q.shape)}, {list(c.shape)}"
        )
    # mean and std over the whole image do not change under a circular shift
    q = _standardized(q.ravel()).reshape(q.shape)
    c = _standardized(c.reshape(len(c), -1)).reshape(c.shape)
    spectrum = np.fft.rfft(q, axis=1)[None] * np.conj(np.fft.rfft(c, axis=2))  # [K, H, F]
    return spectrum.sum(axis=1), q.size


def _standardized(x: np.ndarray) -> np.ndarray:
    """Zero mean, unit std over the last axis (all zeros where the std is 0)."""
    x = x - x.mean(axis=-1, keepdims=True)
    std = x.std(axis=-1, keepdims=True)
    return np.divide(x, std, out=np.zeros_like(x), where=std > 1e-12)


def rerank(
    found: Retrieval,
    range_query: np.ndarray,
    range_db: np.ndarray,
    weight: float,
    top_k: int | None = None,
) -> Retrieval:
    """``found`` re-ordered by ``distance - weight * NCC_max`` of ``range_query`` ``[H, W]``
    with the candidates' range images ``range_db[found.indices]`` (``range_db`` ``[N, H, W]``).

    Only the first ``top_k`` candidates (all if None) are re-ranked; the others follow in
    their descriptor order with score inf, NCC nan and shift -1. The result carries
    ``scores`` (best first), ``range_ncc`` and ``shift_cols`` per candidate; ``distances``
    stay the descriptor distances.
    """
    n = len(found.indices) if top_k is None else min(top_k, len(found.indices))
    ncc = np.full(len(found.indices), np.nan)
    shift_cols = np.full(len(found.indices), -1, dtype=np.int64)
    scores = np.full(len(found.indices), np.inf)
    if n:
        ncc[:n], shift_cols[:n] = yaw_ncc(range_query, range_db[found.indices[:n]])
        scores[:n] = found.distances[:n] - weight * ncc[:n]
    order = np.argsort(scores, kind="stable")
    return replace(
        found,
        indices=found.indices[order],
        positions_xyz=found.positions_xyz[order],
        distances=found.distances[order],
        scores=scores[order],
        range_ncc=ncc[order],
        shift_cols=shift_cols[order],
    )
