"""Rotated-box overlap: BEV and 3D IoU and GIoU for all pairs of two box sets, vectorised.

Boxes are ``(N, 7)`` arrays ``x, y, z, length, width, height, heading`` (DESIGN §3); ``z`` is the
box centre, boxes are yawed about z only.

Definitions (A, B two boxes; ``area`` in the ground plane, ``vol`` the volume):

- BEV IoU: ``I / U`` with ``I = area(A ∩ B)`` of the two rotated rectangles and
  ``U = area(A) + area(B) - I``.
- 3D IoU (Waymo, DESIGN §5): ``I3 / U3`` with ``I3 = area(A ∩ B) * h_overlap`` (``h_overlap`` the
  overlap of the two z intervals) and ``U3 = vol(A) + vol(B) - I3``.
- BEV GIoU (Rezatofighi 2019, as in SimpleTrack's ``giou2d``): ``I / U - (C - U) / C`` where ``C``
  is the area of the convex hull of the 8 corners of the two rectangles.
- 3D GIoU (SimpleTrack's ``giou3d``): ``I3 / U3 - (C3 - U3) / C3`` with ``C3 = C * h_union``,
  ``h_union = max(top) - min(bottom)`` the height of the smallest z interval holding both boxes.

All values are symmetric in A and B, and invariant to rotating a box by 180° (a rectangle is the
same set of points). IoU lies in [0, 1], GIoU in (-1, 1]. Pairs with zero union (degenerate boxes)
have IoU 0 and GIoU -1 (GIoU: 0 when ``C`` is 0 too, i.e. both boxes collapse to the same point).

Only pairs whose circumscribed circles overlap (and, in 3D, whose z intervals overlap) can
intersect; the exact polygon clipping (Sutherland-Hodgman, compiled with numba) runs only on those.
GIoU needs the convex hull of every pair, which is cheap (8 points), so it is computed for all.
"""

from __future__ import annotations

import numba
import numpy as np

from sttrack.types import FloatArray

__all__ = ["bev_corners", "bev_giou", "bev_intersection", "bev_iou", "giou_3d", "hull_area_into",
           "hull_area_pair", "intersection_area_into", "intersection_area_pair", "iou_3d",
           "iou_3d_pair"]


def bev_corners(boxes: FloatArray) -> FloatArray:
    """Ground-plane corners of rotated boxes, counter-clockwise.

    Args:
        boxes: (N, 7) boxes.

    Returns:
        (N, 4, 2) corner x, y, counter-clockwise starting at front-left.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    half_l = 0.5 * boxes[:, 3]
    half_w = 0.5 * boxes[:, 4]
    # Local corners (front-left, rear-left, rear-right, front-right) are counter-clockwise.
    local_x = np.stack([half_l, -half_l, -half_l, half_l], axis=1)
    local_y = np.stack([half_w, half_w, -half_w, -half_w], axis=1)
    c = np.cos(boxes[:, 6])[:, None]
    s = np.sin(boxes[:, 6])[:, None]
    x = boxes[:, 0:1] + c * local_x - s * local_y
    y = boxes[:, 1:2] + s * local_x + c * local_y
    return np.stack([x, y], axis=2)


@numba.njit(cache=True, inline="always")
def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@numba.njit(cache=True)
def _polygon_area(px: np.ndarray, py: np.ndarray, n: int) -> float:
    area = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0  # no integer division in the inner loops
        area += px[i] * py[j] - px[j] * py[i]
    return 0.5 * area


@numba.njit(cache=True)
def intersection_area_pair(ca: np.ndarray, cb: np.ndarray) -> float:
    """Area of the intersection of two convex quadrilaterals (counter-clockwise (4, 2) corners).

    Sutherland-Hodgman: clip ``ca`` by each edge of ``cb``. A crossing point is computed only
    between two vertices strictly on opposite sides, so no division by zero can occur, and
    coincident edges (identical boxes) are handled exactly.
    """
    return intersection_area_into(ca, cb, np.empty((4, 16)))


@numba.njit(cache=True)
def intersection_area_into(ca: np.ndarray, cb: np.ndarray, work: np.ndarray) -> float:
    """:func:`intersection_area_pair` with caller-owned scratch, for compiled loops over pairs.

    Args:
        ca: (4, 2) counter-clockwise corners.
        cb: (4, 2) counter-clockwise corners.
        work: (4, 16) scratch (overwritten), so that a loop over many pairs allocates nothing.

    Returns:
        The intersection area.
    """
    px = work[0]
    py = work[1]
    qx = work[2]
    qy = work[3]
    n = 4
    for i in range(4):
        px[i] = ca[i, 0]
        py[i] = ca[i, 1]
    for e in range(4):
        e1 = e + 1 if e < 3 else 0
        ax = cb[e, 0]
        ay = cb[e, 1]
        bx = cb[e1, 0]
        by = cb[e1, 1]
        m = 0
        d_first = _cross(ax, ay, bx, by, px[0], py[0])
        di = d_first
        for i in range(n):
            # Each vertex's side is computed once (it is the next edge's start); same values.
            if i + 1 < n:
                j = i + 1
                dj = _cross(ax, ay, bx, by, px[j], py[j])
            else:
                j = 0
                dj = d_first
            if di >= 0.0:
                qx[m] = px[i]
                qy[m] = py[i]
                m += 1
            if (di >= 0.0 and dj < 0.0) or (di < 0.0 and dj >= 0.0):
                t = di / (di - dj)
                qx[m] = px[i] + t * (px[j] - px[i])
                qy[m] = py[i] + t * (py[j] - py[i])
                m += 1
            di = dj
        n = m
        if n < 3:
            return 0.0
        px, qx = qx, px  # the clipped polygon becomes the input of the next edge
        py, qy = qy, py
    return max(_polygon_area(px, py, n), 0.0)


@numba.njit(cache=True)
def hull_area_pair(ca: np.ndarray, cb: np.ndarray) -> float:
    """Area of the convex hull of the 8 corners of two quadrilaterals (Andrew's monotone chain)."""
    return hull_area_into(ca, cb, np.empty((4, 16)))


@numba.njit(cache=True)
def hull_area_into(ca: np.ndarray, cb: np.ndarray, work: np.ndarray) -> float:
    """:func:`hull_area_pair` with caller-owned scratch, for compiled loops over pairs.

    Args:
        ca: (4, 2) corners.
        cb: (4, 2) corners.
        work: (4, 16) scratch (overwritten).

    Returns:
        The area of the convex hull of the 8 corners.
    """
    xs = work[0]
    ys = work[1]
    for i in range(4):
        xs[i] = ca[i, 0]
        ys[i] = ca[i, 1]
        xs[4 + i] = cb[i, 0]
        ys[4 + i] = cb[i, 1]
    # Insertion sort by (x, y): 8 points.
    for i in range(1, 8):
        x = xs[i]
        y = ys[i]
        j = i - 1
        while j >= 0 and (xs[j] > x or (xs[j] == x and ys[j] > y)):
            xs[j + 1] = xs[j]
            ys[j + 1] = ys[j]
            j -= 1
        xs[j + 1] = x
        ys[j + 1] = y
    hx = work[2]
    hy = work[3]
    k = 0
    for i in range(8):
        while k >= 2 and _cross(hx[k - 2], hy[k - 2], hx[k - 1], hy[k - 1], xs[i], ys[i]) <= 0.0:
            k -= 1
        hx[k] = xs[i]
        hy[k] = ys[i]
        k += 1
    lower = k + 1
    for i in range(6, -1, -1):
        while k >= lower and _cross(hx[k - 2], hy[k - 2], hx[k - 1], hy[k - 1], xs[i], ys[i]) <= 0.0:
            k -= 1
        hx[k] = xs[i]
        hy[k] = ys[i]
        k += 1
    k -= 1  # the last point repeats the first
    if k < 3:
        return 0.0
    return max(_polygon_area(hx, hy, k), 0.0)


@numba.njit(cache=True)
def iou_3d_pair(box_a: np.ndarray, corners_a: np.ndarray, box_b: np.ndarray,
                corners_b: np.ndarray) -> float:
    """3D IoU of one pair, for compiled callers (same definition as :func:`iou_3d`).

    Args:
        box_a: (7,) box.
        corners_a: (4, 2) its counter-clockwise BEV corners (:func:`bev_corners`).
        box_b: (7,) box.
        corners_b: (4, 2) its corners.
    """
    top = min(box_a[2] + 0.5 * box_a[5], box_b[2] + 0.5 * box_b[5])
    bottom = max(box_a[2] - 0.5 * box_a[5], box_b[2] - 0.5 * box_b[5])
    if top <= bottom:
        return 0.0
    inter = intersection_area_pair(corners_a, corners_b) * (top - bottom)
    union = box_a[3] * box_a[4] * box_a[5] + box_b[3] * box_b[4] * box_b[5] - inter
    if inter <= 0.0 or union <= 0.0:
        return 0.0
    return min(inter / union, 1.0)


@numba.njit(cache=True)
def _pair_areas(corners_a: np.ndarray, corners_b: np.ndarray, ii: np.ndarray,
                jj: np.ndarray) -> np.ndarray:
    out = np.empty(len(ii))
    for k in range(len(ii)):
        out[k] = intersection_area_pair(corners_a[ii[k]], corners_b[jj[k]])
    return out


@numba.njit(cache=True)
def _all_hull_areas(corners_a: np.ndarray, corners_b: np.ndarray) -> np.ndarray:
    out = np.empty((corners_a.shape[0], corners_b.shape[0]))
    for i in range(corners_a.shape[0]):
        for j in range(corners_b.shape[0]):
            out[i, j] = hull_area_pair(corners_a[i], corners_b[j])
    return out


def _as_boxes(boxes: FloatArray) -> FloatArray:
    return np.ascontiguousarray(np.asarray(boxes, dtype=np.float64).reshape(-1, 7))


def _candidates(a: FloatArray, b: FloatArray, three_d: bool) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs that may intersect: circumscribed circles overlap (and z intervals in 3D)."""
    radius_a = 0.5 * np.hypot(a[:, 3], a[:, 4])
    radius_b = 0.5 * np.hypot(b[:, 3], b[:, 4])
    dist2 = (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2
    near = dist2 <= (radius_a[:, None] + radius_b[None, :]) ** 2
    if three_d:
        near &= np.abs(a[:, None, 2] - b[None, :, 2]) < 0.5 * (a[:, None, 5] + b[None, :, 5])
    ii, jj = np.nonzero(near)
    return ii.astype(np.int64), jj.astype(np.int64)


def bev_intersection(a: FloatArray, b: FloatArray) -> FloatArray:
    """Ground-plane intersection areas of all pairs.

    Args:
        a: (N, 7) boxes.
        b: (M, 7) boxes.

    Returns:
        (N, M) intersection areas in m².
    """
    a = _as_boxes(a)
    b = _as_boxes(b)
    out = np.zeros((len(a), len(b)))
    ii, jj = _candidates(a, b, three_d=False)
    if len(ii):
        out[ii, jj] = _pair_areas(bev_corners(a), bev_corners(b), ii, jj)
    return out


def _overlaps(a: FloatArray, b: FloatArray, three_d: bool) -> tuple[FloatArray, FloatArray]:
    """Intersection and union (areas, or volumes in 3D) of all pairs."""
    a = _as_boxes(a)
    b = _as_boxes(b)
    inter = np.zeros((len(a), len(b)))
    ii, jj = _candidates(a, b, three_d)
    if len(ii):
        inter[ii, jj] = _pair_areas(bev_corners(a), bev_corners(b), ii, jj)
    size_a = a[:, 3] * a[:, 4]
    size_b = b[:, 3] * b[:, 4]
    if three_d:
        if len(ii):
            top = np.minimum(a[ii, 2] + 0.5 * a[ii, 5], b[jj, 2] + 0.5 * b[jj, 5])
            bottom = np.maximum(a[ii, 2] - 0.5 * a[ii, 5], b[jj, 2] - 0.5 * b[jj, 5])
            inter[ii, jj] *= np.maximum(top - bottom, 0.0)
        size_a = size_a * a[:, 5]
        size_b = size_b * b[:, 5]
    union = size_a[:, None] + size_b[None, :] - inter
    return inter, union


def _ratio(num: FloatArray, den: FloatArray) -> FloatArray:
    out = np.zeros(np.broadcast_shapes(num.shape, den.shape))
    np.divide(num, den, out=out, where=den > 0)
    return out


def bev_iou(a: FloatArray, b: FloatArray) -> FloatArray:
    """Bird's-eye-view IoU of rotated boxes, all pairs.

    Args:
        a: (N, 7) boxes.
        b: (M, 7) boxes.

    Returns:
        (N, M) IoU in [0, 1].
    """
    inter, union = _overlaps(a, b, three_d=False)
    return np.clip(_ratio(inter, union), 0.0, 1.0)


def iou_3d(a: FloatArray, b: FloatArray) -> FloatArray:
    """3D IoU of rotated boxes (BEV intersection × z overlap / union volume), all pairs.

    Args:
        a: (N, 7) boxes.
        b: (M, 7) boxes.

    Returns:
        (N, M) IoU in [0, 1].
    """
    inter, union = _overlaps(a, b, three_d=True)
    return np.clip(_ratio(inter, union), 0.0, 1.0)


def _giou(a: FloatArray, b: FloatArray, three_d: bool) -> FloatArray:
    a = _as_boxes(a)
    b = _as_boxes(b)
    inter, union = _overlaps(a, b, three_d)
    hull = _all_hull_areas(bev_corners(a), bev_corners(b))
    if three_d:
        top = np.maximum(a[:, None, 2] + 0.5 * a[:, None, 5], b[None, :, 2] + 0.5 * b[None, :, 5])
        bottom = np.minimum(a[:, None, 2] - 0.5 * a[:, None, 5],
                            b[None, :, 2] - 0.5 * b[None, :, 5])
        hull = hull * (top - bottom)
    # The hull holds the union, up to rounding; never let rounding push GIoU outside [-1, 1]:
    # IoU can round above 1, and the clipped "polygon" of two crossing zero-area boxes can round
    # to a few 1e-16 m², a negative union, a penalty above 1 (a zero union gives IoU 0 and a
    # penalty of exactly 1 under a positive hull: -1 without a special case).
    hull = np.maximum(hull, union)
    iou = _ratio(inter, union)
    penalty = _ratio(hull - union, hull)
    return np.clip(iou - penalty, -1.0, 1.0)


def bev_giou(a: FloatArray, b: FloatArray) -> FloatArray:
    """Bird's-eye-view generalised IoU (SimpleTrack's ``giou2d``), all pairs.

    Args:
        a: (N, 7) boxes.
        b: (M, 7) boxes.

    Returns:
        (N, M) GIoU in [-1, 1]: ``IoU - (C - U) / C``, ``C`` the convex-hull area of both.
    """
    return _giou(a, b, three_d=False)


def giou_3d(a: FloatArray, b: FloatArray) -> FloatArray:
    """3D generalised IoU (SimpleTrack's ``giou3d``), all pairs.

    Args:
        a: (N, 7) boxes.
        b: (M, 7) boxes.

    Returns:
        (N, M) GIoU in [-1, 1]: ``IoU3 - (C3 - U3) / C3``, ``C3`` = convex-hull area × the
        height of the union of the two z intervals.
    """
    return _giou(a, b, three_d=True)
