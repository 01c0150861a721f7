"""Class-gated Hungarian assignment of detections to tracks.

Given an ``(M, N)`` cost matrix between M tracks and N detections (lower is better), a gate per
pair (a pair with cost above its gate, or of different types, can never match) and the types,
:func:`assign` solves the minimum-cost assignment (Kuhn-Munkres, ``scipy``'s
``linear_sum_assignment``) separately per class — the blocks are small and independent — and
returns only admissible pairs. Every pair the solver picks that is not admissible is dropped, so
the result is the optimal assignment among admissible pairs with non-admissible costs set to a
large constant (a track may stay unmatched rather than take a gated-out detection).

:func:`assign_pairs` solves the same problem from a sparse, row-major list of candidate pairs
(what :func:`giou_pairs` computes: only pairs within a centre distance), restricted to some tracks
and detections — the KF's two stages share one list and never build an ``(M, N)`` matrix. Both
go through one core (admissible pairs -> isolated pairs + one Hungarian sub-problem), so they
give the same pairs.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
from scipy.optimize import linear_sum_assignment

from sttrack.geometry.iou import hull_area_into, intersection_area_into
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


@numba.njit(cache=True)
def _split(ei: np.ndarray, ej: np.ndarray, ec: np.ndarray, m: int, n: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Splits the admissible pairs into isolated ones and one Hungarian sub-problem.

    Args:
        ei: (K,) track of each admissible pair, pairs in row-major order (track, then detection).
        ej: (K,) detection of each pair.
        ec: (K,) cost of each pair.
        m: number of tracks.
        n: number of detections.

    Returns:
        (S,) rows and (S,) columns of the isolated pairs (sole candidate of both ends); the rows
        (R,) and columns (C,) with candidates that are not isolated, ascending; their (R, C) cost
        matrix with inadmissible pairs set to a constant above any sum of admissible costs; and
        its (R, C) admissible mask.
    """
    row_deg = np.zeros(m, np.int64)
    col_deg = np.zeros(n, np.int64)
    row_last = np.empty(m, np.int64)  # read only at rows with a candidate
    total = 0.0
    for k in range(len(ei)):  # row-major, so the sum (and the constant) never depends on layout
        row_deg[ei[k]] += 1
        col_deg[ej[k]] += 1
        row_last[ei[k]] = ej[k]
        total += abs(ec[k])
    single_r = np.zeros(m, np.int64)
    single_c = np.zeros(m, np.int64)
    col_single = np.zeros(n, np.bool_)
    row_pos = np.full(m, -1, np.int64)
    s = 0
    rest_r = np.zeros(m, np.int64)
    r = 0
    for i in range(m):
        if row_deg[i] == 1 and col_deg[row_last[i]] == 1:
            single_r[s] = i
            single_c[s] = row_last[i]
            col_single[row_last[i]] = True
            s += 1
        elif row_deg[i] > 0:
            rest_r[r] = i
            row_pos[i] = r
            r += 1
    rest_c = np.zeros(n, np.int64)
    col_pos = np.empty(n, np.int64)  # read only at the columns of the dense problem
    c2 = 0
    for j in range(n):
        if col_deg[j] > 0 and not col_single[j]:
            rest_c[c2] = j
            col_pos[j] = c2
            c2 += 1
    big = 1e6 + 2.0 * total
    sub = np.full((r, c2), big)
    sub_ok = np.zeros((r, c2), np.bool_)
    for k in range(len(ei)):
        a = row_pos[ei[k]]
        if a >= 0:  # a pair of a non-isolated track never has an isolated detection
            sub[a, col_pos[ej[k]]] = ec[k]
            sub_ok[a, col_pos[ej[k]]] = True
    return single_r[:s], single_c[:s], rest_r[:r], rest_c[:c2], sub, sub_ok


@numba.njit(cache=True)
def _admissible_dense(cost: np.ndarray, gate: np.ndarray, track_types: np.ndarray,
                      det_types: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Admissible pairs of an (M, N) cost matrix, row-major (gate (M, N), broadcast or not)."""
    m, n = cost.shape
    ok = np.zeros((m, n), np.bool_)
    k = 0
    for i in range(m):
        for j in range(n):
            c = cost[i, j]
            if track_types[i] == det_types[j] and np.isfinite(c) and c <= gate[i, j]:
                ok[i, j] = True
                k += 1
    ei = np.empty(k, np.int64)
    ej = np.empty(k, np.int64)
    ec = np.empty(k)
    k = 0
    for i in range(m):
        for j in range(n):
            if ok[i, j]:
                ei[k] = i
                ej[k] = j
                ec[k] = cost[i, j]
                k += 1
    return ei, ej, ec


@numba.njit(cache=True)
def _split_admissible(ei: np.ndarray, ej: np.ndarray, ec: np.ndarray, gate: np.ndarray,
                      track_types: np.ndarray, det_types: np.ndarray, track_ok: np.ndarray,
                      det_ok: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                 np.ndarray]:
    """:func:`_split` of the candidate pairs that are admissible and join allowed ends."""
    keep = np.empty(len(ei), np.bool_)
    k = 0
    for e in range(len(ei)):
        i = ei[e]
        j = ej[e]
        c = ec[e]
        keep[e] = (track_ok[i] and det_ok[j] and track_types[i] == det_types[j]
                   and np.isfinite(c) and c <= gate[i])
        k += keep[e]
    oi = np.empty(k, np.int64)
    oj = np.empty(k, np.int64)
    oc = np.empty(k)
    k = 0
    for e in range(len(ei)):
        if keep[e]:
            oi[k] = ei[e]
            oj[k] = ej[e]
            oc[k] = ec[e]
            k += 1
    return _split(oi, oj, oc, len(track_types), len(det_types))


@numba.njit(cache=True)
def _merge(single_r: np.ndarray, single_c: np.ndarray, rest_r: np.ndarray, rest_c: np.ndarray,
           r: np.ndarray, c: np.ndarray, sub_ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The isolated pairs plus the admissible pairs of the Hungarian solution, by row."""
    s = len(single_r)
    rows = np.empty(s + len(r), np.int64)
    cols = np.empty(s + len(r), np.int64)
    rows[:s] = single_r
    cols[:s] = single_c
    k = s
    for p in range(len(r)):
        if sub_ok[r[p], c[p]]:  # a picked inadmissible pair is no match
            rows[k] = rest_r[r[p]]
            cols[k] = rest_c[c[p]]
            k += 1
    order = np.argsort(rows[:k])  # rows are distinct: any sort gives this order
    return rows[:k][order], cols[:k][order]


def _solve(split: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
           ) -> tuple[np.ndarray, np.ndarray]:
    """Solves a :func:`_split` problem; (K,) rows ascending and (K,) their columns."""
    rows, cols, rest_r, rest_c, sub, sub_ok = split
    if len(rest_r):  # a row that is not isolated has a column that is not: both or neither
        r, c = linear_sum_assignment(sub)
        return _merge(rows, cols, rest_r, rest_c, r, c, sub_ok)  # type: ignore[no-any-return]
    return rows, cols


def assign_pairs(
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray],
    track_types: np.ndarray,
    det_types: np.ndarray,
    gate: FloatArray,
    track_ok: np.ndarray,
    det_ok: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`assign` on a sparse list of candidate pairs, restricted to some tracks and detections.

    Gives exactly what :func:`assign` gives on the dense (M, N) matrix that is inf outside the
    pairs, restricted to the rows ``track_ok`` and the columns ``det_ok`` (indices stay those of
    the full problem), without building that matrix.

    Args:
        pairs: (K,) track indices, (K,) detection indices and (K,) costs of the candidate pairs,
            in row-major order (by track, then detection), as :func:`giou_pairs` returns them.
        track_types: (M,) object types of the tracks.
        det_types: (N,) object types of the detections.
        gate: (M,) maximum admissible cost of each track (inclusive).
        track_ok: (M,) bool, the tracks that take part.
        det_ok: (N,) bool, the detections that take part.

    Returns:
        (K,) matched track indices, ascending, and (K,) their detection indices.
    """
    return _solve(_split_admissible(pairs[0], pairs[1], pairs[2], gate, track_types, det_types,
                                    track_ok, det_ok))


def assign(
    cost: FloatArray,
    track_types: np.ndarray,
    det_types: np.ndarray,
    gate: FloatArray | float,
) -> Assignment:
    """Minimum-cost assignment among admissible pairs (same type, finite cost within the gate).

    Inadmissible pairs cost a constant larger than any admissible sum, so the solver first
    maximises the number of admissible pairs, then minimises their cost; picked inadmissible pairs
    are dropped. The admissible pairs form a bipartite graph whose connected components are
    independent problems: a pair that is the only candidate of both its track and its detection
    is matched directly, and one Hungarian solve covers the rest (types never share a component,
    so this is the per-class solution).

    Args:
        cost: (M, N) pair costs (lower is better); NaN or inf means inadmissible.
        track_types: (M,) object types of the tracks.
        det_types: (N,) object types of the detections.
        gate: scalar or (M, N) / (M, 1) / (1, N) maximum admissible cost (inclusive).

    Returns:
        The matched pairs (ordered by track index) and the unmatched indices.
    """
    cost = np.ascontiguousarray(cost, np.float64)
    m, n = cost.shape
    gate_mg = np.broadcast_to(np.asarray(gate, np.float64), (m, n))  # a view: no copy
    ei, ej, ec = _admissible_dense(cost, gate_mg, np.asarray(track_types), np.asarray(det_types))
    rows, cols = _solve(_split(ei, ej, ec, m, n))
    t_free = np.ones(m, bool)
    t_free[rows] = False
    d_free = np.ones(n, bool)
    d_free[cols] = False
    return Assignment(rows, cols, np.flatnonzero(t_free), np.flatnonzero(d_free))


# ---------------------------------------------------------------------------------------------
# Costs


@numba.njit(cache=True)
def _corners_into(box: np.ndarray, out: np.ndarray) -> None:
    c = np.cos(box[6])
    s = np.sin(box[6])
    hl = 0.5 * box[3]
    hw = 0.5 * box[4]
    lx = (hl, -hl, -hl, hl)  # front-left, rear-left, rear-right, front-right: counter-clockwise
    ly = (hw, hw, -hw, -hw)
    for k in range(4):
        out[k, 0] = box[0] + c * lx[k] - s * ly[k]
        out[k, 1] = box[1] + s * lx[k] + c * ly[k]


@numba.njit(cache=True)
def _all_corners(boxes: np.ndarray) -> np.ndarray:
    out = np.empty((boxes.shape[0], 4, 2))
    for i in range(boxes.shape[0]):
        _corners_into(boxes[i], out[i])
    return out


@numba.njit(cache=True)
def _giou3d_near(a: np.ndarray, b: np.ndarray, i: int, j: int, ca: np.ndarray, cb: np.ndarray,
                 work: np.ndarray, circles_meet: bool) -> float:
    """3D GIoU of ``a[i]``, ``b[j]``.

    ``circles_meet`` False: their circumscribed circles are known to be apart (the intersection
    is then empty and not computed).
    """
    top_i = min(a[i, 2] + 0.5 * a[i, 5], b[j, 2] + 0.5 * b[j, 5])
    bot_i = max(a[i, 2] - 0.5 * a[i, 5], b[j, 2] - 0.5 * b[j, 5])
    inter = 0.0
    if top_i > bot_i and circles_meet:  # else the boxes are disjoint
        inter = intersection_area_into(ca, cb, work) * (top_i - bot_i)
    vol_a = a[i, 3] * a[i, 4] * a[i, 5]
    vol_b = b[j, 3] * b[j, 4] * b[j, 5]
    union = vol_a + vol_b - inter
    top_u = max(a[i, 2] + 0.5 * a[i, 5], b[j, 2] + 0.5 * b[j, 5])
    bot_u = min(a[i, 2] - 0.5 * a[i, 5], b[j, 2] - 0.5 * b[j, 5])
    hull = max(hull_area_into(ca, cb, work) * (top_u - bot_u), union)
    if union <= 0.0:
        return -1.0 if hull > 0.0 else 0.0
    # >= -1 without a clamp: inter / union >= 0 and (hull - union) / hull <= 1 in floats too
    return min(inter / union - (hull - union) / hull, 1.0)


@numba.njit(cache=True)
def _giou3d_pairs(a: np.ndarray, b: np.ndarray, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
    out = np.empty(len(ii))
    corners_a = _all_corners(a)
    corners_b = _all_corners(b)
    work = np.empty((4, 16))
    for k in range(len(ii)):
        # no shortcut for disjoint pairs: the clipping finds their empty intersection
        out[k] = _giou3d_near(a, b, ii[k], jj[k], corners_a[ii[k]], corners_b[jj[k]], work, True)
    return out


def giou_3d_pairs(a: FloatArray, b: FloatArray, ii: np.ndarray, jj: np.ndarray) -> FloatArray:
    """3D GIoU of selected pairs only (same definition as :func:`sttrack.geometry.iou.giou_3d`).

    The tracker gates pairs by centre distance first, so only a few of the M x N pairs need the
    polygon clipping; this reuses the geometry module's compiled clipping and hull primitives
    (and its corner convention) on those pairs.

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
    return _giou3d_pairs(np.ascontiguousarray(a, np.float64), np.ascontiguousarray(b, np.float64),
                         np.asarray(ii, np.int64), np.asarray(jj, np.int64))


@numba.njit(cache=True)
def _giou_pairs(a: np.ndarray, b: np.ndarray, ta: np.ndarray, tb: np.ndarray,
                max_dist: np.ndarray, giou_min: np.ndarray, det_ok: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = a.shape[0]
    n = b.shape[0]
    cap = m + n  # grown when a row does not fit
    ei = np.empty(cap, np.int64)
    ej = np.empty(cap, np.int64)
    ec = np.empty(cap)
    count = 0
    row_j = np.empty(n, np.int64)
    row_c = np.empty(n)
    corners_b = _all_corners(b)
    diag_b = np.empty(n)
    for j in range(n):
        diag_b[j] = np.hypot(b[j, 3], b[j, 4])
    ca = np.empty((4, 2))
    work = np.empty((4, 16))
    # Sweep over detections sorted by x: each track looks only at |dx| <= its max distance.
    order = np.argsort(b[:, 0])
    xs = b[order, 0]
    for i in range(m):
        d = max_dist[i]
        lo = np.searchsorted(xs, a[i, 0] - d)
        hi = np.searchsorted(xs, a[i, 0] + d, side="right")
        if lo >= hi:
            continue
        _corners_into(a[i], ca)
        diag_a = np.hypot(a[i, 3], a[i, 4])
        row_n = 0
        for k in range(lo, hi):
            j = order[k]
            if ta[i] != tb[j] or not det_ok[j]:
                continue
            dx = a[i, 0] - b[j, 0]
            dy = a[i, 1] - b[j, 1]
            d2 = dx * dx + dy * dy
            if d2 > d * d:
                continue
            reach = 0.5 * (diag_a + diag_b[j])
            if d2 > reach * reach or abs(a[i, 2] - b[j, 2]) >= 0.5 * (a[i, 5] + b[j, 5]):
                # Disjoint boxes: GIoU = U / C - 1 <= 0. With a positive gate they never match;
                # otherwise bound C from below by the hull of the two inscribed discs (a
                # trapezoid d (ra + rb) plus two half discs) times the taller height, and skip
                # pairs whose bound already fails the gate. Exact: no admissible pair is lost.
                if giou_min[i] > 0.0:
                    continue
                ra = 0.5 * min(a[i, 3], a[i, 4])
                rb = 0.5 * min(b[j, 3], b[j, 4])
                hull_lb = (np.sqrt(d2) * (ra + rb) + 0.5 * np.pi * (ra * ra + rb * rb)) * max(
                    a[i, 5], b[j, 5])
                union = a[i, 3] * a[i, 4] * a[i, 5] + b[j, 3] * b[j, 4] * b[j, 5]
                if union / hull_lb - 1.0 < giou_min[i]:
                    continue
            cost = 1.0 - _giou3d_near(a, b, i, j, ca, corners_b[j], work, d2 <= reach * reach)
            # Insertion by detection index: the pairs come out row-major.
            p = row_n
            while p > 0 and row_j[p - 1] > j:
                row_j[p] = row_j[p - 1]
                row_c[p] = row_c[p - 1]
                p -= 1
            row_j[p] = j
            row_c[p] = cost
            row_n += 1
        if count + row_n > cap:
            cap = 2 * (count + row_n)
            ei = _grown(ei, cap)
            ej = _grown(ej, cap)
            ec = _grown(ec, cap)
        for p in range(row_n):
            ei[count] = i
            ej[count] = row_j[p]
            ec[count] = row_c[p]
            count += 1
    return ei[:count], ej[:count], ec[:count]


@numba.njit(cache=True)
def _grown(values: np.ndarray, size: int) -> np.ndarray:
    out = np.empty(size, values.dtype)
    out[:len(values)] = values
    return out


def giou_pairs(
    track_boxes: FloatArray,
    det_boxes: FloatArray,
    track_types: np.ndarray,
    det_types: np.ndarray,
    max_center_dist: FloatArray,
    giou_min: FloatArray | None = None,
    det_ok: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate pairs of :func:`giou_cost` as a sparse list (its finite entries).

    Args:
        track_boxes: (M, 7) predicted track boxes.
        det_boxes: (N, 7) detection boxes.
        track_types: (M,) types.
        det_types: (N,) types.
        max_center_dist: (M,) per-track BEV centre-distance prefilter in metres.
        giou_min: (M,) the gate each track will apply (see :func:`giou_cost`).
        det_ok: (N,) bool, the detections to pair (default: all).

    Returns:
        (K,) track indices, (K,) detection indices and (K,) costs ``1 - GIoU3D`` of the same-type
        pairs whose centres are within the distance (less those that provably fail the gate),
        row-major: by track, then detection.
    """
    m, n = len(track_boxes), len(det_boxes)
    if m == 0 or n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return _giou_pairs(np.ascontiguousarray(track_boxes, np.float64),
                       np.ascontiguousarray(det_boxes, np.float64),
                       np.asarray(track_types), np.asarray(det_types),
                       np.asarray(max_center_dist, np.float64),
                       np.full(m, -np.inf) if giou_min is None else np.asarray(giou_min, np.float64),
                       np.ones(n, np.bool_) if det_ok is None else np.asarray(det_ok, np.bool_))


def giou_cost(
    track_boxes: FloatArray,
    det_boxes: FloatArray,
    track_types: np.ndarray,
    det_types: np.ndarray,
    max_center_dist: FloatArray,
    giou_min: FloatArray | None = None,
) -> FloatArray:
    """``1 - GIoU3D`` for same-type pairs whose centres are within a distance; inf elsewhere.

    Args:
        track_boxes: (M, 7) predicted track boxes.
        det_boxes: (N, 7) detection boxes.
        track_types: (M,) types.
        det_types: (N,) types.
        max_center_dist: (M,) per-track BEV centre-distance prefilter in metres.
        giou_min: (M,) the gate each track will apply (GIoU >= giou_min); where it is positive,
            disjoint pairs (which have GIoU <= 0) are left at inf without computing them.

    Returns:
        (M, N) cost in [0, 2], inf where not a candidate.
    """
    out = np.full((len(track_boxes), len(det_boxes)), np.inf)
    ei, ej, ec = giou_pairs(track_boxes, det_boxes, track_types, det_types, max_center_dist,
                            giou_min)
    out[ei, ej] = ec
    return out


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
