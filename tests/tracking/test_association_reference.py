"""The association's compiled GIoU against the geometry module's (itself checked against
shapely with independently built corners), on pairs chosen to hit its shortcuts: centres level in
x or y (zero offsets), circumscribed circles that barely overlap, nested and disjoint boxes."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.geometry.iou import giou_3d
from sttrack.tracking.association import giou_3d_pairs, giou_cost, giou_pairs, mahalanobis_cost


def _boxes(seed):
    rng = np.random.default_rng(seed)
    n = 60
    a = np.column_stack([rng.uniform(-8, 8, (n, 2)), rng.normal(0, 0.2, n),
                         rng.uniform(0.5, 5, n), rng.uniform(0.5, 2.5, n), rng.uniform(1, 2, n),
                         rng.uniform(-np.pi, np.pi, n)])
    b = a + np.column_stack([rng.normal(0, 1.5, (n, 2)), rng.normal(0, 0.2, n),
                             rng.normal(0, 0.3, (n, 3)), rng.normal(0, 0.5, n)])
    b[:, 3:6] = np.abs(b[:, 3:6]) + 0.3
    b[:20, 1] = a[:20, 1]  # level in y: dy == 0 exactly
    b[20:30, 0] = a[20:30, 0]  # level in x
    # circles just touching: centre distance = the sum of the half diagonals, less a hair
    d = 0.5 * (np.hypot(a[30:40, 3], a[30:40, 4]) + np.hypot(b[30:40, 3], b[30:40, 4])) - 1e-3
    b[30:40, 0] = a[30:40, 0] + d
    b[30:40, 1] = a[30:40, 1]
    return a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_giou_equals_the_geometry_module(seed):
    a, b = _boxes(seed)
    want = giou_3d(a, b)
    types = np.ones(len(a), np.int8)
    cost = giou_cost(a, b, types, types, np.full(len(a), 1e3))
    np.testing.assert_allclose(1.0 - cost, want, atol=1e-12)
    ii, jj, cc = giou_pairs(a, b, types, types, np.full(len(a), 1e3))
    np.testing.assert_allclose(1.0 - cc, want[ii, jj], atol=1e-12)
    assert len(ii) == len(a) * len(b)
    idx = np.arange(len(a))
    np.testing.assert_allclose(giou_3d_pairs(a, b, idx, idx), np.diag(want), atol=1e-12)
    assert (np.diag(want)[:30] > 0).sum() > 10  # the level pairs do overlap


@pytest.mark.parametrize("max_dist_m", [1.0, 3.0], ids=["1 m gate", "3 m gate"])
def test_sparse_pairs_are_exactly_those_within_the_centre_gate(max_dist_m):
    """The BEV centre-distance gate of giou_pairs: a pair far apart in y but level in x is out
    (a mutant ``dx * dx - dy * dy`` let such pairs through and survived the suite)."""
    a, b = _boxes(0)
    types = np.ones(len(a), np.int8)
    ii, jj, cc = giou_pairs(a, b, types, types, np.full(len(a), max_dist_m))
    dist = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    within = set(zip(*np.nonzero(dist <= max_dist_m), strict=True))
    assert set(zip(ii.tolist(), jj.tolist(), strict=True)) <= within
    np.testing.assert_allclose(1.0 - cc, giou_3d(a, b)[ii, jj], atol=1e-12)


def test_degenerate_boxes_have_the_geometry_modules_giou():
    """Boxes of zero volume (flat, or a zero length): union 0. giou_3d defines GIoU -1 when the
    hull still has volume (boxes apart) and 0 when it has none; the compiled pairs follow it
    (a mutant returning -2 there survived the suite)."""
    flat = np.array([[0.0, 0.0, 0.0, 4.0, 2.0, 0.0, 0.3],      # flat, at z 0
                     [10.0, 3.0, 1.0, 4.0, 2.0, 0.0, 1.0],     # flat, higher and apart
                     [0.0, 0.0, 0.0, 0.0, 2.0, 1.5, 0.0]])     # zero length
    other = np.array([[0.5, 0.0, 2.0, 4.0, 2.0, 0.0, 0.0],     # flat, above the first
                      [10.0, 3.0, 1.0, 4.0, 2.0, 0.0, 1.0],    # the same flat box
                      [6.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.5]])    # zero length, apart
    want = giou_3d(flat, other)
    assert (want == -1.0).any() and (want == 0.0).any()
    ii, jj = (x.ravel().astype(np.int64) for x in np.indices(want.shape))
    np.testing.assert_allclose(giou_3d_pairs(flat, other, ii, jj), want.ravel(), atol=1e-12)


def test_mahalanobis_cost_is_the_quadratic_form_of_the_inverse_covariance():
    """Against ``d^T S^-1 d`` with numpy's inverse, for correlated (non-diagonal) covariances."""
    rng = np.random.default_rng(12)
    m, n = 6, 9
    a = rng.normal(size=(m, 2, 2))
    cov = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(2)  # SPD, off-diagonal terms of either sign
    pred = rng.uniform(-20, 20, (m, 2))
    det = rng.uniform(-20, 20, (n, 2))
    det[0] = pred[0] + [1.5, 0.0]  # dy == 0 and dx == 0 pairs: no division hides in the form
    det[1] = pred[1] + [0.0, -2.0]
    track_types = np.array([1, 1, 2, 2, 4, 1], np.int8)
    det_types = np.array([1, 1, 1, 2, 2, 4, 4, 1, 2], np.int8)
    got = mahalanobis_cost(cov, pred, det, track_types, det_types)
    d = det[None, :, :] - pred[:, None, :]
    want = np.einsum("mni,mij,mnj->mn", d, np.linalg.inv(cov), d)
    same = track_types[:, None] == det_types[None, :]
    np.testing.assert_allclose(got[same], want[same], rtol=1e-9, atol=1e-12)
    assert np.isposinf(got[~same]).all()


@pytest.mark.parametrize("gate", [-0.6, -0.3, -0.1])
def test_gated_pairs_keep_every_pair_that_passes_the_gate(gate):
    """giou_pairs skips disjoint pairs whose GIoU is provably below the gate (a lower bound of the
    hull from the boxes' inscribed discs): every pair that passes the gate, by the geometry
    module's exact GIoU, must still be listed. Tall, narrow boxes (pedestrians: height above
    width) make a wrong disc radius (the height for the width) over-prune."""
    rng = np.random.default_rng(5)
    n = 80
    a = np.column_stack([rng.uniform(-6, 6, (n, 2)), np.zeros(n), rng.uniform(0.4, 0.9, (n, 2)),
                         rng.uniform(1.5, 2.0, n), rng.uniform(-np.pi, np.pi, n)])
    b = a.copy()
    b[:, 0:2] += rng.normal(0.0, 0.8, (n, 2))
    b[:, 3:5] = rng.uniform(0.4, 0.9, (n, 2))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    # stacked pairs: apart in height only, a small box under a large one (the bound's branch for
    # vertically disjoint boxes, where the centres can be close)
    b[:20, 0:2] = a[:20, 0:2] + rng.normal(0.0, 0.2, (20, 2))
    b[:20, 3:5] = rng.uniform(2.0, 3.0, (20, 2))
    b[:20, 2] = a[:20, 2] + 0.5 * (a[:20, 5] + b[:20, 5]) + 0.05
    types = np.ones(n, np.int8)
    ii, jj, cc = giou_pairs(a, b, types, types, np.full(n, 3.0), np.full(n, gate))
    exact = giou_3d(a, b)
    dist = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    must = set(zip(*np.nonzero((dist <= 3.0) & (exact >= gate)), strict=True))
    assert len(must) > 30 and sum(exact[p] <= 0 for p in must) >= 15  # disjoint pairs among them
    assert must <= set(zip(ii.tolist(), jj.tolist(), strict=True))
    np.testing.assert_allclose(1.0 - cc, exact[ii, jj], atol=1e-12)


def test_giou_costs_stay_in_their_range_for_identical_boxes():
    """giou_cost's documented range [0, 2]: for identical boxes the polygon areas round to a GIoU
    a few ulps above 1 (a cost of about -5e-15 for 22 of these 2000 boxes without the clamp)."""
    rng = np.random.default_rng(0)
    n = 2000
    boxes = np.column_stack([rng.uniform(-500, 500, (n, 2)), rng.uniform(-1, 1, n),
                             rng.uniform(0.3, 6, (n, 3)), rng.uniform(-np.pi, np.pi, n)])
    types = np.zeros(n, np.int8)
    ei, ej, ec = giou_pairs(boxes, boxes, types, types, np.full(n, 0.01))
    same = ei == ej
    assert same.sum() == n
    assert (ec[same] >= 0.0).all() and (ec <= 2.0).all()


def test_pairs_that_provably_fail_the_gate_are_left_out():
    """giou_pairs' documented pruning ("less those that provably fail the gate"): two unit cubes
    4 m apart have GIoU 2 / 5 - 1 = -0.6, and their hull's lower bound proves it under -0.1, so
    a gate of -0.1 leaves the pair out; without a gate it is listed at cost 1.6."""
    a = np.array([[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]])
    b = np.array([[4.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]])
    types = np.zeros(1, np.int8)
    ei, ej, ec = giou_pairs(a, b, types, types, np.full(1, 10.0))
    assert ei.tolist() == [0] and ej.tolist() == [0]
    np.testing.assert_allclose(ec, [1.6], rtol=1e-12)
    ei, ej, ec = giou_pairs(a, b, types, types, np.full(1, 10.0), giou_min=np.full(1, -0.1))
    assert ei.size == 0
    # a gate the pair passes keeps it (the bound only removes pairs it proves fail)
    ei, ej, ec = giou_pairs(a, b, types, types, np.full(1, 10.0), giou_min=np.full(1, -0.65))
    assert ei.tolist() == [0]


def test_the_pruning_bound_uses_each_box_s_own_dimensions():
    """The hull bound of two disjoint boxes that are neither cubes nor alike: a (4 x 1 x 2 m)
    and b (4 x 1 x 1.5 m) end to end, centres 8 m apart. Union 14, hull 12 x 1 x 2 = 24: GIoU
    -0.417. The bound (the inscribed discs' hull 8 + pi / 4 m^2 times the taller 2 m) is 17.57,
    proving GIoU < -0.203: a gate of -0.45 keeps the pair, one of -0.15 leaves it out. Any box
    dimension read from the wrong column moves the bound across one of the two gates."""
    a = np.array([[0.0, 0.0, 0.0, 4.0, 1.0, 2.0, 0.0]])
    b = np.array([[8.0, 0.0, 0.0, 4.0, 1.0, 1.5, 0.0]])
    types = np.zeros(1, np.int8)
    ei, _, ec = giou_pairs(a, b, types, types, np.full(1, 10.0), giou_min=np.full(1, -0.45))
    assert ei.tolist() == [0]
    np.testing.assert_allclose(1.0 - ec, [14 / 24 - 1], rtol=1e-12)
    ei, _, _ = giou_pairs(a, b, types, types, np.full(1, 10.0), giou_min=np.full(1, -0.15))
    assert ei.size == 0


def test_a_zero_gate_keeps_touching_boxes():
    """Two unit cubes stacked face to face are disjoint with GIoU exactly 0 (their union fills
    the hull): a gate of 0 admits them, so giou_pairs must list the pair (only positive gates
    exclude every disjoint pair)."""
    a = np.array([[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]])
    b = np.array([[0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0]])
    types = np.zeros(1, np.int8)
    ei, _, ec = giou_pairs(a, b, types, types, np.full(1, 10.0), giou_min=np.zeros(1))
    assert ei.tolist() == [0] and ec.tolist() == [1.0]


def test_positive_gates_leave_out_every_disjoint_pair():
    """With a positive gate no disjoint pair can pass (their GIoU is <= 0), so giou_pairs leaves
    them all out, even where the hull bound is too loose to prove it: a box stacked on another
    (level centres, apart in height) has a bound far above any gate."""
    a = np.array([[0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0]])
    b = np.array([[0.2, 0.1, 1.6, 4.0, 2.0, 1.5, 0.3]])  # 0.1 m above the first
    types = np.zeros(1, np.int8)
    assert giou_pairs(a, b, types, types, np.full(1, 10.0))[0].tolist() == [0]
    assert giou_pairs(a, b, types, types, np.full(1, 10.0), np.full(1, 0.3))[0].size == 0


@pytest.mark.parametrize("gate", [-0.6, -0.3, -0.1])
def test_gated_pairs_keep_every_pair_that_passes_the_gate_short_and_wide(gate):
    """The pruning's completeness (as above) for boxes lower than 1 m and boxes whose width
    exceeds their length: the hull bound scales with the taller height and takes each disc
    radius from the shorter side, and a bound that divides by the height, or takes a radius from
    the width alone, prunes admissible pairs of such boxes."""
    rng = np.random.default_rng(8)
    n = 80
    a = np.column_stack([rng.uniform(-6, 6, (n, 2)), np.zeros(n), rng.uniform(0.3, 0.6, n),
                         rng.uniform(1.0, 2.0, n), rng.uniform(0.2, 0.6, n),
                         rng.uniform(-np.pi, np.pi, n)])  # width > length, below 1 m
    b = a.copy()
    b[:, 0:2] += rng.normal(0.0, 0.8, (n, 2))
    b[:, 3] = rng.uniform(0.3, 0.6, n)
    b[:, 4] = rng.uniform(1.0, 2.0, n)
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    types = np.ones(n, np.int8)
    ii, jj, cc = giou_pairs(a, b, types, types, np.full(n, 3.0), np.full(n, gate))
    exact = giou_3d(a, b)
    dist = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    must = set(zip(*np.nonzero((dist <= 3.0) & (exact >= gate)), strict=True))
    assert len(must) > 30 and sum(exact[p] <= 0 for p in must) >= 15
    assert must <= set(zip(ii.tolist(), jj.tolist(), strict=True))
    np.testing.assert_allclose(1.0 - cc, exact[ii, jj], atol=1e-12)


def test_a_detection_exactly_at_the_distance_is_a_candidate():
    """The centre-distance prefilter is inclusive: a detection 5 m away (3-4-5) from a track
    whose distance is 5 m is listed, one a little further is not."""
    a = np.array([[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]])
    b = np.array([[3.0, 4.0, 0.0, 1.0, 1.0, 1.0, 0.0], [3.0, 4.001, 0.0, 1.0, 1.0, 1.0, 0.0]])
    ei, ej, _ = giou_pairs(a, b, np.zeros(1, np.int8), np.zeros(2, np.int8), np.full(1, 5.0))
    assert ei.tolist() == [0] and ej.tolist() == [0]


def test_no_pairs_give_no_gious():
    boxes = np.array([[0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0]])
    out = giou_3d_pairs(boxes, boxes, np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert out.shape == (0,) and out.dtype == np.float64


def test_tracks_with_more_candidates_than_the_first_buffer():
    """giou_pairs' output grows past its first capacity (M + N pairs): five tracks among 60
    detections, each within distance of all of them, list 300 pairs, row-major, exact costs."""
    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(-0.5, 0.5, (5, 2)), np.zeros(5), np.full(5, 4.0),
                         np.full(5, 2.0), np.full(5, 1.5), rng.uniform(-np.pi, np.pi, 5)])
    b = np.column_stack([rng.uniform(-3, 3, (60, 2)), np.zeros(60), np.full(60, 4.0),
                         np.full(60, 2.0), np.full(60, 1.5), rng.uniform(-np.pi, np.pi, 60)])
    ii, jj, cc = giou_pairs(a, b, np.zeros(5, np.int8), np.zeros(60, np.int8), np.full(5, 10.0))
    assert ii.tolist() == [i for i in range(5) for _ in range(60)]
    assert jj.tolist() == list(range(60)) * 5
    np.testing.assert_allclose(1.0 - cc, giou_3d(a, b).ravel(), atol=1e-12)


@pytest.mark.parametrize(("m", "n"), [(0, 3), (3, 0), (0, 0)])
def test_no_tracks_or_no_detections_give_no_pairs(m, n):
    ii, jj, cc = giou_pairs(np.zeros((m, 7)), np.zeros((n, 7)), np.zeros(m, np.int8),
                            np.zeros(n, np.int8), np.full(m, 5.0))
    assert (ii.shape, jj.shape, cc.shape) == ((0,), (0,), (0,))
    assert (ii.dtype, jj.dtype, cc.dtype) == (np.int64, np.int64, np.float64)


def test_degenerate_boxes_with_a_small_hull():
    """Two flat boxes (zero height) 0.1 m apart in height: union 0, hull 0.25 m x 0.1 m. giou_3d
    says -1 (the hull has volume, however small); a test of the hull against 1 instead of 0 gives
    0 here and nowhere in the test above."""
    a = np.array([[0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0]])
    b = np.array([[0.0, 0.0, 0.1, 0.5, 0.5, 0.0, 0.0]])
    want = giou_3d(a, b)
    assert want[0, 0] == -1.0
    idx = np.zeros(1, np.int64)
    assert giou_3d_pairs(a, b, idx, idx).tolist() == [-1.0]
