from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from sttrack.geometry.iou import (
    bev_corners,
    bev_giou,
    bev_intersection,
    bev_iou,
    giou_3d,
    iou_3d,
    iou_3d_pair,
)


def _corners(box):
    """(4, 2) ground-plane corners built here, not with the project's bev_corners: a rectangle
    of length l along the heading, width w across it, rotated by +yaw (counter-clockwise)."""
    x, y, _, length, width, _, yaw = (float(v) for v in box)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [length / 2, width / 2]
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    return local @ rot.T + [x, y]


def _poly(box):
    return shapely.Polygon(_corners(box))


def _inside(inner, outer, tol=1e-12):
    """Whether every corner of rectangle ``inner`` lies in rectangle ``outer`` (half-plane test)."""
    co = _corners(outer)
    for p in _corners(inner):
        for k in range(4):
            e = co[(k + 1) % 4] - co[k]
            if e[0] * (p[1] - co[k][1]) - e[1] * (p[0] - co[k][0]) < -tol * max(1.0, np.hypot(*e)):
                return False
    return True


def _bev_intersection_ref(a, b):
    """Intersection area of two rectangles: shapely, except for nesting, which shapely 2.2
    gets wrong when the nested box touches the outer one's edges (it returns area 0, e.g. a
    1 x 1 square at the end of a 2 x 1 box); a nested rectangle's intersection is itself."""
    if _inside(a, b):
        return a[3] * a[4]
    if _inside(b, a):
        return b[3] * b[4]
    return _poly(a).intersection(_poly(b)).area


def _ref(a, b):
    """Reference: (bev_iou, iou_3d, bev_giou, giou_3d) of one pair."""
    inter = _bev_intersection_ref(a, b)
    union = a[3] * a[4] + b[3] * b[4] - inter
    hull = shapely.MultiPoint(np.vstack([_corners(a), _corners(b)])).convex_hull.area
    top = min(a[2] + a[5] / 2, b[2] + b[5] / 2)
    bottom = max(a[2] - a[5] / 2, b[2] - b[5] / 2)
    inter3 = inter * max(top - bottom, 0.0)
    union3 = a[3] * a[4] * a[5] + b[3] * b[4] * b[5] - inter3
    h_union = max(a[2] + a[5] / 2, b[2] + b[5] / 2) - min(a[2] - a[5] / 2, b[2] - b[5] / 2)
    bev = inter / union
    iou3 = inter3 / union3
    return bev, iou3, bev - (hull - union) / hull, iou3 - (hull * h_union - union3) / (hull * h_union)


box = st.tuples(
    st.floats(-6, 6), st.floats(-6, 6), st.floats(-1, 1),
    st.floats(0.2, 8), st.floats(0.2, 4), st.floats(0.2, 3), st.floats(-4, 4),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(box, min_size=1, max_size=4), st.lists(box, min_size=1, max_size=4))
def test_parity_with_shapely(boxes_a, boxes_b):
    a = np.array(boxes_a)
    b = np.array(boxes_b)
    got = [bev_iou(a, b), iou_3d(a, b), bev_giou(a, b), giou_3d(a, b)]
    for i in range(len(a)):
        for j in range(len(b)):
            ref = _ref(a[i], b[j])
            for k in range(4):
                assert got[k][i, j] == pytest.approx(ref[k], abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(box, min_size=1, max_size=5), st.lists(box, min_size=1, max_size=5))
def test_symmetric_and_180_invariant(boxes_a, boxes_b):
    a = np.array(boxes_a)
    b = np.array(boxes_b)
    flipped = a.copy()
    flipped[:, 6] += np.pi
    for fn in (bev_iou, iou_3d, bev_giou, giou_3d):
        m = fn(a, b)
        np.testing.assert_allclose(m, fn(b, a).T, atol=1e-12)
        np.testing.assert_allclose(m, fn(flipped, b), atol=1e-9)


CAR = [0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.3]


def _shift(box, dx=0.0, dy=0.0, dz=0.0, dyaw=0.0, **size):
    out = list(box)
    out[0] += dx
    out[1] += dy
    out[2] += dz
    out[6] += dyaw
    for k, v in size.items():
        out[{"l": 3, "w": 4, "h": 5}[k]] = v
    return out


CASES = [
    # id, a, b, bev_iou, iou_3d, bev_giou, giou_3d
    ("identical", CAR, CAR, 1.0, 1.0, 1.0, 1.0),
    ("rotated by 180 degrees", CAR, _shift(CAR, dyaw=np.pi), 1.0, 1.0, 1.0, 1.0),
    ("rotated by -180 degrees", CAR, _shift(CAR, dyaw=-np.pi), 1.0, 1.0, 1.0, 1.0),
    ("half overlap along x",
     [0, 0, 0, 4, 2, 1, 0], [2, 0, 0, 4, 2, 1, 0], 1 / 3, 1 / 3, 1 / 3, 1 / 3),
    ("shared edge, no overlap",
     [0, 0, 0, 2, 2, 1, 0], [2, 0, 0, 2, 2, 1, 0], 0.0, 0.0, 0.0, 0.0),
    ("far apart",
     [0, 0, 0, 2, 2, 1, 0], [10, 0, 0, 2, 2, 1, 0], 0.0, 0.0, 8 / 24 - 1, 8 / 24 - 1),
    ("nested", [0, 0, 0, 4, 4, 2, 0], [0, 0, 0, 2, 2, 1, 0.7], 0.25, 0.125, 0.25, 0.125),
    ("z disjoint", [0, 0, 0, 2, 2, 1, 0], [0, 0, 2, 2, 2, 1, 0], 1.0, 0.0, 1.0, -1 / 3),
    ("half z overlap", [0, 0, 0, 2, 2, 2, 0], [0, 0, 1, 2, 2, 2, 0], 1.0, 1 / 3, 1.0, 1 / 3),
    ("square rotated 45 degrees", [0, 0, 0, 2, 2, 1, 0], [0, 0, 0, 2, 2, 1, np.pi / 4],
     (8 * (np.sqrt(2) - 1)) / (8 - 8 * (np.sqrt(2) - 1)),
     (8 * (np.sqrt(2) - 1)) / (8 - 8 * (np.sqrt(2) - 1)), None, None),
    ("zero width box", [0, 0, 0, 2, 0, 1, 0], [0, 0, 0, 2, 2, 1, 0], 0.0, 0.0, None, None),
    ("two zero-size boxes", [0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0], 0.0, 0.0, 0.0, 0.0),
    # two segments (zero width) whose hull is a triangle (b's lower end is inside it): no
    # union, a hull of 5 m² (5 m³): GIoU = 0 - 1
    ("segments, triangular hull", [2, 0, 0, 4, 0, 1, 0], [2, 1.5, 0, 2, 0, 1, np.pi / 2],
     0.0, 0.0, -1.0, -1.0),
    # no volume in the union, a hull of 2 x 2 x 1 m: the 3D GIoU is IoU 0 - penalty 1
    ("flat boxes apart in z", [0, 0, 0, 2, 2, 0, 0], [0, 0, 1, 2, 2, 0, 0], 1.0, 0.0, 1.0, -1.0),
    # shapely 2.2 gives area 0 for these two (a nested box touching the outer box's edges)
    ("nested at the end, shared edges", [0, 0, 0, 1, 1, 1, np.pi / 2],
     [0, 0.5, 0, 2, 1, 1, np.pi / 2], 0.5, 0.5, 0.5, 0.5),
    ("nested thin box, shared ends", [0, 0, 0, 0.5, 0.2, 1, 4.0], [0, 0, 0, 0.5, 1, 1, 4.0],
     0.2, 0.2, 0.2, 0.2),
    # the 4 x 2 box yawed +30 degrees about its centre covers the point (1.5, 0.8); yawed -30 it
    # does not: the second box (a 0.2 x 0.2 square there) is inside only with the right sign
    ("yaw sign", [0, 0, 0, 4, 2, 1, np.pi / 6], [1.5, 0.8, 0, 0.2, 0.2, 1, 0.0],
     0.04 / 8, 0.04 / 8, None, None),
]


@pytest.mark.parametrize(("a", "b", "bev", "iou3", "gbev", "g3"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_cases(a, b, bev, iou3, gbev, g3):
    a = np.array([a], float)
    b = np.array([b], float)
    assert bev_iou(a, b)[0, 0] == pytest.approx(bev, abs=1e-12)
    assert iou_3d(a, b)[0, 0] == pytest.approx(iou3, abs=1e-12)
    if gbev is not None:
        assert bev_giou(a, b)[0, 0] == pytest.approx(gbev, abs=1e-12)
        assert giou_3d(a, b)[0, 0] == pytest.approx(g3, abs=1e-12)
    # the ground-plane intersection itself, whatever the heights: IoU x union = area
    areas = a[0, 3] * a[0, 4] + b[0, 3] * b[0, 4]
    assert bev_intersection(a, b)[0, 0] == pytest.approx(bev * areas / (1 + bev), abs=1e-12)
    for fn in (bev_iou, iou_3d, bev_giou, giou_3d, bev_intersection):
        assert np.isfinite(fn(a, b)).all()


@pytest.mark.parametrize("yaw", [0.0, 0.3, np.pi / 2, -2.0, np.pi], ids=str)
def test_bev_corners_rotate_counter_clockwise(yaw):
    box = np.array([[1.0, -2.0, 0.5, 4.0, 2.0, 1.5, yaw]])
    np.testing.assert_allclose(bev_corners(box)[0], _corners(box[0]), atol=1e-12)


@pytest.mark.parametrize(("n", "m"), [(0, 0), (0, 3), (3, 0)], ids=["both empty", "a empty",
                                                                     "b empty"])
def test_empty_inputs(n, m):
    a = np.zeros((n, 7))
    b = np.ones((m, 7))
    for fn in (bev_iou, iou_3d, bev_giou, giou_3d, bev_intersection):
        assert fn(a, b).shape == (n, m)


def test_prefilter_matches_exhaustive():
    rng = np.random.default_rng(3)
    n = 300
    a = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.normal(0, 0.3, n),
                         rng.uniform(0.5, 6, n), rng.uniform(0.5, 3, n), rng.uniform(1, 2, n),
                         rng.uniform(-4, 4, n)])
    b = a + np.column_stack([rng.normal(0, 0.8, (n, 2)), np.zeros((n, 4)), rng.normal(0, 0.3, n)])
    got = bev_intersection(a, b)
    assert (got > 0).sum() >= n // 2  # the prefilter keeps true overlaps
    pa = [_poly(x) for x in a]
    pb = [_poly(x) for x in b]
    for i in range(0, n, 7):
        for j in range(n):
            assert got[i, j] == pytest.approx(pa[i].intersection(pb[j]).area, abs=1e-9)


def test_compiled_pair_iou_equals_the_vectorised_one():
    rng = np.random.default_rng(5)
    a = np.column_stack([rng.uniform(-3, 3, (40, 2)), rng.normal(0, 0.5, 40),
                         rng.uniform(0.3, 5, (40, 3)), rng.uniform(-4, 4, 40)])
    b = a[rng.permutation(40)] + rng.normal(0, 0.3, (40, 7)) * [1, 1, 1, 0, 0, 0, 1]
    ca, cb = bev_corners(a), bev_corners(b)
    want = iou_3d(a, b)
    got = np.array([[iou_3d_pair(a[i], ca[i], b[j], cb[j]) for j in range(40)] for i in range(40)])
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert (want > 0).sum() > 40


def test_a_box_with_itself_scores_one_at_most() -> None:
    """Rounding: the clipped area of a box with itself comes out up to ~2e-12 above or below its
    l x w (about half the boxes each way), so the unclipped ratio can exceed 1. The documented
    range [0, 1] (GIoU [-1, 1]) holds exactly, and the self-score is 1 within rounding."""
    rng = np.random.default_rng(7)
    a = np.column_stack([rng.normal(0, 50, (400, 3)), rng.uniform(0.2, 12, (400, 3)),
                         rng.uniform(-4, 4, 400)])
    for fn in (bev_iou, iou_3d, bev_giou, giou_3d):
        self_score = np.diag(fn(a, a))
        assert self_score.max() <= 1.0, fn.__name__
        np.testing.assert_allclose(self_score, 1.0, rtol=0, atol=1e-10, err_msg=fn.__name__)
    corners = bev_corners(a)
    pair = np.array([iou_3d_pair(a[i], corners[i], a[i], corners[i]) for i in range(len(a))])
    assert pair.max() <= 1.0
    np.testing.assert_allclose(pair, 1.0, rtol=0, atol=1e-10)


def test_crossing_zero_area_boxes_stay_in_range() -> None:
    """Boxes of zero length are segments; where two cross, the clipped "polygon" can round to an
    area of ~2e-16 m², which makes the union negative and the unclipped GIoU -1 - 2e-16 (found
    on random segments; a zero union alone gives exactly -1). Half the boxes are flat too."""
    rng = np.random.default_rng(11)
    n = 150
    a = np.column_stack([rng.normal(0, 1, (n, 3)), rng.uniform(0.5, 5, (n, 3)),
                         rng.uniform(-4, 4, n)])
    a[:, 3] = 0.0
    a[: n // 2, 5] = 0.0
    b = a[::-1]
    for fn, low in ((bev_iou, 0.0), (iou_3d, 0.0), (bev_giou, -1.0), (giou_3d, -1.0)):
        score = fn(a, b)
        assert score.min() >= low and score.max() <= 1.0, fn.__name__
    ca, cb = bev_corners(a), bev_corners(b)
    pair = np.array([[iou_3d_pair(a[i], ca[i], b[j], cb[j]) for j in range(n)] for i in range(n)])
    assert pair.min() >= 0.0 and pair.max() <= 1.0
