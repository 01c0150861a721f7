"""Class-gated Hungarian assignment of detections to tracks.

Given an ``(M, N)`` cost matrix between M tracks and N detections (lower is better), a gate per
pair (a pair with cost above its gate, or of different types, can never match) and the types,
:func:`assign` solves the minimum-cost assignment (Kuhn-Munkres, ``scipy``'s
``linear_sum_assignment``) separately per class — the blocks are small and independent — and
returns only admissible pairs. Every pair the solver picks that is not admissible is dropped, so
the result is the optimal assignment among admissible pairs with non-admissible costs set to a
large constant (a track may stay unmatched rather than take a gated-out detection).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from sttrack.types import FloatArray


@dataclasses.dataclass(frozen=True, eq=False)
class Assignment:
    """Result of :func:`assign`.

    Attributes:
        tracks: (K,) matched track indices.
        detections: (K,) matched detection indices (``detections[k]`` goes with ``tracks[k]``).
        unmatched_tracks: (M - K,) track indices, ascending.
        unmatched_detections: (N - K,) detection indices, ascending.
    """

    tracks: np.ndarray
    detections: np.ndarray
    unmatched_tracks: np.ndarray
    unmatched_detections: np.ndarray


def assign(
    cost: FloatArray,
    track_types: np.ndarray,
    det_types: np.ndarray,
    gate: FloatArray | float,
) -> Assignment:
    """Minimum-cost assignment among admissible pairs, solved per class.

    Args:
        cost: (M, N) pair costs (lower is better); NaN or inf means inadmissible.
        track_types: (M,) object types of the tracks.
        det_types: (N,) object types of the detections.
        gate: scalar or (M, N) / (M, 1) / (1, N) maximum admissible cost (inclusive).

    Returns:
        The matched pairs (ordered by track index) and the unmatched indices.
    """
    cost = np.asarray(cost, np.float64)
    m, n = cost.shape
    admissible = np.isfinite(cost) & (cost <= gate)
    admissible &= np.asarray(track_types)[:, None] == np.asarray(det_types)[None, :]
    rows_out: list[np.ndarray] = []
    cols_out: list[np.ndarray] = []
    if m and n and admissible.any():
        big = 1e6 + (np.abs(cost[admissible]).max() if admissible.any() else 0.0) * 2.0
        for t in np.unique(track_types):
            ti = np.flatnonzero(track_types == t)
            di = np.flatnonzero(det_types == t)
            if len(ti) == 0 or len(di) == 0:
                continue
            block_ok = admissible[np.ix_(ti, di)]
            if not block_ok.any():
                continue
            # Only rows/cols with at least one admissible pair take part (smaller problem).
            r_any = np.flatnonzero(block_ok.any(axis=1))
            c_any = np.flatnonzero(block_ok.any(axis=0))
            sub_ok = block_ok[np.ix_(r_any, c_any)]
            sub = np.where(sub_ok, cost[np.ix_(ti[r_any], di[c_any])], big)
            r, c = linear_sum_assignment(sub)
            keep = sub_ok[r, c]
            rows_out.append(ti[r_any[r[keep]]])
            cols_out.append(di[c_any[c[keep]]])
    rows = np.concatenate(rows_out) if rows_out else np.zeros(0, np.int64)
    cols = np.concatenate(cols_out) if cols_out else np.zeros(0, np.int64)
    order = np.argsort(rows, kind="stable")
    rows, cols = rows[order].astype(np.int64), cols[order].astype(np.int64)
    t_free = np.ones(m, bool)
    t_free[rows] = False
    d_free = np.ones(n, bool)
    d_free[cols] = False
    return Assignment(rows, cols, np.flatnonzero(t_free), np.flatnonzero(d_free))
