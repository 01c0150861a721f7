"""CLEAR-MOT counts (MOTA, S-MOTA, MOTP, MOTP_S) of DESIGN §5 and their summaries.

Counts of one sequence are a ``(S, 2, K, NUM_FIELDS)`` int64 array: S subsets (0: all ranges, then
one per range bin; a range bin keeps only the gts *and* preds whose BEV centre distance from the
ego lies in it, and is then evaluated as a sequence of its own), 2 metrics (0: MOTA, whose pairs
can match iff IoU ≥ threshold; 1: S-MOTA, which adds the velocity and acceleration tests), K score
cutoffs. Summing such arrays over segments gives the counts of the union.

From the summed counts, per metric: MOTA(c) = 1 − (miss + fp + mismatch) / num_objects_gt at each
cutoff c; the best cutoff maximises it (ties: the lower cutoff, DESIGN §5). MOTP = mean (1 − IoU)
over the matches, and MOTP_S the mean L2 error of position, velocity and acceleration over the
matches (by the gt's speed bin and over all), both at MOTA's best cutoff.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sttrack.metrics.matching import (
    F_BIN_COUNT,
    F_ERR_SUM,
    F_FP,
    F_LARGE,
    F_MATCHES,
    F_MISMATCH,
    F_MISS,
    F_NUM_GT,
    F_SUM_1M_IOU,
    FIXED_POINT,
    NUM_FIELDS,
    sweep,
)
from sttrack.metrics.sequence import ClassSequence

MOTA, S_MOTA = 0, 1
STATES = ("position", "velocity", "acceleration")
SPEED_BINS = ("static", "slow", "fast")


def float32_cutoffs(cutoffs: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Cutoffs rounded to float32 like the scores, so that a score of 0.01 passes cutoff 0.01."""
    return np.asarray(cutoffs, np.float32).astype(np.float64)


def clear_counts(seq: ClassSequence, cutoffs: np.ndarray, num_range_bins: int) -> np.ndarray:
    """Counts of one sequence for every subset, metric and cutoff.

    Args:
        seq: the sequence.
        cutoffs: (K,) float64 cutoffs (see :func:`float32_cutoffs`).
        num_range_bins: number of range bins R (S = R + 1 subsets).

    Returns:
        (R + 1, 2, K, NUM_FIELDS) int64.
    """
    out = np.zeros((num_range_bins + 1, 2, len(cutoffs), NUM_FIELDS), np.int64)
    for s in range(num_range_bins + 1):
        sub = seq if s == 0 else seq.subset(seq.gt_range_bin == s - 1, seq.pr_range_bin == s - 1)
        if len(sub.gt_code) == 0 and len(sub.pr_code) == 0:
            continue
        for m, ok in ((MOTA, sub.edge_ok), (S_MOTA, sub.edge_state_ok)):
            out[s, m] = sweep(
                sub.gt_off, sub.gt_code, sub.gt_counts, sub.gt_speed_bin, sub.n_gt_codes,
                sub.pr_off, sub.pr_code, sub.pr_score, sub.n_pr_codes,
                sub.edge_off, sub.edge_gt, sub.edge_pr, sub.edge_iou, ok, sub.edge_err,
                sub.edge_large, cutoffs)
    return out


def mota_curve(counts: np.ndarray) -> np.ndarray:
    """MOTA at every cutoff from (K, NUM_FIELDS) counts; NaN where there is no gt."""
    num_gt = counts[:, F_NUM_GT].astype(np.float64)
    errors = (counts[:, F_MISS] + counts[:, F_FP] + counts[:, F_MISMATCH]).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(num_gt > 0, 1.0 - errors / np.maximum(num_gt, 1.0), np.nan)


def best_cutoff_index(counts: np.ndarray) -> int:
    """Index of the cutoff with the highest MOTA (the lowest such cutoff on ties)."""
    curve = mota_curve(counts)
    if np.isnan(curve).all():
        return 0
    return int(np.nanargmax(curve))


def _mean(total: float, count: float) -> float | None:
    return total / count if count > 0 else None


def summarize(counts: np.ndarray, cutoffs: tuple[float, ...] | np.ndarray) -> dict[str, Any] | None:
    """MOTA-family metrics of one class (and subset) from its (2, K, NUM_FIELDS) counts.

    Returns:
        ``None`` when the class has no gt; else a dict with ``num_objects_gt, mota, motp, fp,
        miss, mismatch, score_cutoff, s_mota, s_mota_score_cutoff, motp_s`` (fractions; a mean
        over no pairs is ``None``).
    """
    k = best_cutoff_index(counts[MOTA])
    row = counts[MOTA, k]
    num_gt = int(row[F_NUM_GT])
    if num_gt == 0 and counts[MOTA, :, F_NUM_GT].max() == 0:
        return None
    ks = best_cutoff_index(counts[S_MOTA])
    denom = max(num_gt, 1)
    motp_s: dict[str, dict[str, float | int | None]] = {}
    for s, state in enumerate(STATES):
        entry: dict[str, float | int | None] = {}
        for b, name in enumerate(SPEED_BINS):
            entry[name] = _mean(row[F_ERR_SUM + 3 * s + b] / FIXED_POINT, row[F_BIN_COUNT + b])
        entry["all"] = _mean(row[F_ERR_SUM + 3 * s:F_ERR_SUM + 3 * s + 3].sum() / FIXED_POINT,
                             row[F_BIN_COUNT:F_BIN_COUNT + 3].sum())
        entry["num_large_errors"] = int(row[F_LARGE + 3 * s:F_LARGE + 3 * s + 3].sum())
        motp_s[state] = entry
    return {
        "num_objects_gt": num_gt,
        "mota": float(mota_curve(counts[MOTA])[k]),
        "motp": _mean(row[F_SUM_1M_IOU] / FIXED_POINT, row[F_MATCHES]),
        "fp": row[F_FP] / denom,
        "miss": row[F_MISS] / denom,
        "mismatch": row[F_MISMATCH] / denom,
        "score_cutoff": float(cutoffs[k]),
        "s_mota": float(mota_curve(counts[S_MOTA])[ks]),
        "s_mota_score_cutoff": float(cutoffs[ks]),
        "motp_s": motp_s,
    }
