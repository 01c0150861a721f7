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

import numba
import numpy as np
from scipy.optimize import linear_sum_assignment

from sttrack.geometry.iou import bev_corners, hull_area_pair, intersection_area_pair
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


# ---------------------------------------------------------------------------------------------
# Costs


@numba.njit(cache=True)
def _giou3d_pairs(corners_a: np.ndarray, corners_b: np.ndarray, a: np.ndarray, b: np.ndarray,
                  ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
    out = np.empty(len(ii))
    for k in range(len(ii)):
        i = ii[k]
        j = jj[k]
        top_i = min(a[i, 2] + 0.5 * a[i, 5], b[j, 2] + 0.5 * b[j, 5])
        bot_i = max(a[i, 2] - 0.5 * a[i, 5], b[j, 2] - 0.5 * b[j, 5])
        inter = 0.0
        if top_i > bot_i:
            inter = intersection_area_pair(corners_a[i], corners_b[j]) * (top_i - bot_i)
        vol_a = a[i, 3] * a[i, 4] * a[i, 5]
        vol_b = b[j, 3] * b[j, 4] * b[j, 5]
        union = vol_a + vol_b - inter
        top_u = max(a[i, 2] + 0.5 * a[i, 5], b[j, 2] + 0.5 * b[j, 5])
        bot_u = min(a[i, 2] - 0.5 * a[i, 5], b[j, 2] - 0.5 * b[j, 5])
        hull = max(hull_area_pair(corners_a[i], corners_b[j]) * (top_u - bot_u), union)
        if union <= 0.0:
            out[k] = -1.0 if hull > 0.0 else 0.0
        else:
            out[k] = min(max(inter / union - (hull - union) / hull, -1.0), 1.0)
    return out


def giou_3d_pairs(a: FloatArray, b: FloatArray, ii: np.ndarray, jj: np.ndarray) -> FloatArray:
    """3D GIoU of selected pairs only (same definition as :func:`sttrack.geometry.iou.giou_3d`).

    The tracker gates pairs by centre distance first, so only a few of the M x N pairs need the
    polygon clipping; this reuses the geometry module's compiled primitives on those pairs.

    Args:
        a: (M, 7) boxes.
        b: (N, 7) boxes.
        ii: (K,) indices into ``a``.
        jj: (K,) indices into ``b``.

    Returns:
        (K,) GIoU in [-1, 1].
    """
    if len(ii) == 0:
        return np.zeros(0)
    a = np.ascontiguousarray(a, np.float64)
    b = np.ascontiguousarray(b, np.float64)
    return _giou3d_pairs(bev_corners(a), bev_corners(b), a, b, np.asarray(ii, np.int64),
                         np.asarray(jj, np.int64))


def giou_cost(
    track_boxes: FloatArray,
    det_boxes: FloatArray,
    track_types: np.ndarray,
    det_types: np.ndarray,
    max_center_dist: FloatArray,
) -> FloatArray:
    """``1 - GIoU3D`` for same-type pairs whose centres are within a distance; inf elsewhere.

    Args:
        track_boxes: (M, 7) predicted track boxes.
        det_boxes: (N, 7) detection boxes.
        track_types: (M,) types.
        det_types: (N,) types.
        max_center_dist: (M,) per-track BEV centre-distance prefilter in metres.

    Returns:
        (M, N) cost in [0, 2], inf where not a candidate.
    """
    m, n = len(track_boxes), len(det_boxes)
    cost = np.full((m, n), np.inf)
    if m == 0 or n == 0:
        return cost
    d2 = ((track_boxes[:, None, 0] - det_boxes[None, :, 0]) ** 2
          + (track_boxes[:, None, 1] - det_boxes[None, :, 1]) ** 2)
    near = (d2 <= (max_center_dist ** 2)[:, None]) & (track_types[:, None] == det_types[None, :])
    ii, jj = np.nonzero(near)
    cost[ii, jj] = 1.0 - giou_3d_pairs(track_boxes, det_boxes, ii, jj)
    return cost


def mahalanobis_cost(
    innovation_cov: FloatArray, predicted_xy: FloatArray, det_xy: FloatArray,
    track_types: np.ndarray, det_types: np.ndarray,
) -> FloatArray:
    """Squared Mahalanobis distance of detection centres to predicted track centres.

    Args:
        innovation_cov: (M, 2, 2) innovation covariances ``S = H P H^T + R``.
        predicted_xy: (M, 2) predicted centres.
        det_xy: (N, 2) detection centres.
        track_types: (M,) types.
        det_types: (N,) types.

    Returns:
        (M, N) squared distances, inf for pairs of different types.
    """
    s = innovation_cov
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    inv00, inv11, inv01 = s[:, 1, 1] / det, s[:, 0, 0] / det, -s[:, 0, 1] / det
    dx = det_xy[None, :, 0] - predicted_xy[:, None, 0]
    dy = det_xy[None, :, 1] - predicted_xy[:, None, 1]
    d2 = inv00[:, None] * dx * dx + 2.0 * inv01[:, None] * dx * dy + inv11[:, None] * dy * dy
    return np.where(track_types[:, None] == det_types[None, :], d2, np.inf)
