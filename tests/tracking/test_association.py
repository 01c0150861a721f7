"""Sparse association: candidate pairs, the sparse assignment core, the KF's two stages.

The KF never builds an (M, N) cost matrix; these tests hold its sparse path to the dense
definitions (:func:`giou_cost`, :func:`mahalanobis_cost`, :func:`assign`) on the same inputs.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from sttrack.tracking.association import (
    assign,
    assign_pairs,
    giou_cost,
    giou_pairs,
    mahalanobis_cost,
)
from sttrack.tracking.base import detections_in_world
from sttrack.tracking.kalman import AssociationMetric, KalmanConfig, KalmanTracker, MotionModel
from sttrack.tracking.lifecycle import Lifecycle, LifecycleConfig

from .synth import segment_from_world, trajectory


def _boxes(rng: np.random.Generator, n: int, spread: float = 12.0) -> np.ndarray:
    return np.column_stack([rng.uniform(-spread, spread, (n, 2)), rng.uniform(0, 1, n),
                            rng.uniform(0.5, 5, (n, 3)), rng.uniform(-np.pi, np.pi, n)])


def _dense_reference(cost, track_types, det_types, gate, track_ok, det_ok):
    """``assign`` on the rows / columns kept, mapped back to full indices."""
    rows, cols = np.flatnonzero(track_ok), np.flatnonzero(det_ok)
    a = assign(cost[np.ix_(rows, cols)], track_types[rows], det_types[cols], gate[rows, None])
    return rows[a.tracks], cols[a.detections]


@pytest.mark.parametrize(
    ("cost", "track_ok", "det_ok", "pairs"),
    [
        ([[1.0, 5.0], [5.0, 1.0]], [1, 1], [1, 1], [(0, 0), (1, 1)]),
        ([[1.0, 0.5], [0.6, 9.0]], [1, 1], [1, 1], [(0, 1), (1, 0)]),
        ([[1.0, 0.5], [0.6, 9.0]], [1, 1], [1, 0], [(1, 0)]),
        ([[1.0, 0.5], [0.6, 9.0]], [0, 1], [1, 1], [(1, 0)]),
        ([[np.inf, 1.0], [np.inf, np.inf]], [1, 1], [1, 1], [(0, 1)]),
        ([[3.0, 3.5], [1.0, 20.0]], [1, 1], [1, 1], [(0, 1), (1, 0)]),
        ([[20.0, 20.0]], [1], [1, 1], []),
    ],
    ids=["diagonal", "crossed", "column left out", "row left out", "inf is no pair",
         "global optimum", "all gated"],
)
def test_assign_pairs_cases(cost, track_ok, det_ok, pairs):
    cost = np.asarray(cost)
    ii, jj = np.nonzero(np.isfinite(cost))
    types = np.ones(len(cost), np.int8), np.ones(cost.shape[1], np.int8)
    rows, cols = assign_pairs((ii, jj, cost[ii, jj]), *types, np.full(len(cost), 10.0),
                              np.asarray(track_ok, bool), np.asarray(det_ok, bool))
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == pairs


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(0, 9), n=st.integers(0, 9),
       ties=st.booleans())
def test_assign_pairs_equals_dense_assign(seed, m, n, ties):
    rng = np.random.default_rng(seed)
    cost = rng.integers(0, 4, (m, n)).astype(float) if ties else rng.uniform(0, 2, (m, n))
    cost[rng.random((m, n)) < 0.4] = np.inf
    track_types = rng.integers(1, 3, m).astype(np.int8)
    det_types = rng.integers(1, 3, n).astype(np.int8)
    gate = rng.uniform(0.5, 2.5, m)
    track_ok, det_ok = rng.random(m) < 0.8, rng.random(n) < 0.8
    ii, jj = np.nonzero(np.isfinite(cost))
    rows, cols = assign_pairs((ii, jj, cost[ii, jj]), track_types, det_types, gate, track_ok,
                              det_ok)
    ref_rows, ref_cols = _dense_reference(cost, track_types, det_types, gate, track_ok, det_ok)
    np.testing.assert_array_equal(rows, ref_rows)
    np.testing.assert_array_equal(cols, ref_cols)
    assert rows.dtype == cols.dtype == np.int64
    # The definition, without the component split: one solve of the whole restricted matrix,
    # inadmissible pairs at a prohibitive cost. Same number of pairs and the same total cost
    # (the same pairs where the optimum is unique, i.e. without ties).
    admissible = (np.isfinite(cost) & (cost <= gate[:, None]) & track_ok[:, None] & det_ok
                  & (track_types[:, None] == det_types))
    r, c = linear_sum_assignment(np.where(admissible, cost, 1e9))
    keep = admissible[r, c]
    assert len(rows) == keep.sum()
    assert cost[rows, cols].sum() == pytest.approx(cost[r[keep], c[keep]].sum(), abs=1e-9)
    if not ties:
        assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == sorted(
            zip(r[keep].tolist(), c[keep].tolist(), strict=True))


@pytest.mark.parametrize("gmin", [-1.0, -0.5, 0.1], ids=["no gate", "negative gate",
                                                        "positive gate"])
def test_giou_pairs_are_the_finite_costs_row_major(gmin):
    rng = np.random.default_rng(3)
    a = _boxes(rng, 40)
    b = np.vstack([a[:25] + rng.normal(scale=0.4, size=(25, 7)) * [1, 1, 0.1, 0, 0, 0, 0.3],
                   _boxes(rng, 20)])
    ta, tb = rng.integers(1, 3, 40).astype(np.int8), rng.integers(1, 3, 45).astype(np.int8)
    max_dist, giou_min = np.full(40, 4.0), np.full(40, gmin)
    dense = giou_cost(a, b, ta, tb, max_dist, giou_min)
    ii, jj, cc = giou_pairs(a, b, ta, tb, max_dist, giou_min)
    ref_i, ref_j = np.nonzero(np.isfinite(dense))  # numpy gives row-major order
    np.testing.assert_array_equal(ii, ref_i)
    np.testing.assert_array_equal(jj, ref_j)
    np.testing.assert_array_equal(cc, dense[ref_i, ref_j])
    assert len(ii) > 20  # the case has real candidates
    det_ok = rng.random(45) < 0.5
    ki, kj, kc = giou_pairs(a, b, ta, tb, max_dist, giou_min, det_ok)
    keep = det_ok[jj]
    np.testing.assert_array_equal(ki, ii[keep])
    np.testing.assert_array_equal(kj, jj[keep])
    np.testing.assert_array_equal(kc, cc[keep])


def _cluttered_segment(seed: int, frames: int = 30):
    rng = np.random.default_rng(seed)
    n_obj, n_ghost = 25, 25
    trajs = [trajectory(frames, *rng.uniform(-25, 25, 2), *rng.uniform(-8, 8, 2),
                        size=(4.5, 2.0, 1.6)) for _ in range(n_obj)]
    ghosts = [trajectory(frames, *rng.uniform(-25, 25, 2), 0.0, 0.0) for _ in range(n_ghost)]
    boxes = np.stack(trajs + ghosts, 1)
    boxes[:, n_obj:, :2] += rng.normal(scale=2.0, size=(frames, n_ghost, 2))
    present = rng.random(boxes.shape[:2]) < 0.85
    types = np.array([[1, 2, 4][i % 3] for i in range(n_obj + n_ghost)], np.int8)
    return segment_from_world(boxes, types, noise_m=0.3, present=present,
                              scores=rng.uniform(0.0, 1.0, boxes.shape[:2]), seed=seed)


def _two_stage_reference(tracker: KalmanTracker, det):
    """The two-stage association written with dense matrices and ``assign`` (module docstring)."""
    c, types = tracker.config, tracker.life.types
    lookup = tracker._lookup
    usable = np.flatnonzero(det.scores >= c.low_score)
    if c.association is AssociationMetric.GIOU:
        cost = giou_cost(tracker._boxes(), det.boxes[usable], types, det.types[usable],
                         lookup["max_dist"][types], lookup["giou_min"][types])
        gate = (1.0 - lookup["giou_min"][types])[:, None]
    else:
        cost = mahalanobis_cost(tracker._innovation_cov(), tracker._xy(), det.boxes[usable, :2],
                                types, det.types[usable])
        gate = lookup["mahalanobis_max"][types][:, None]
    is_high = det.scores[usable] >= c.high_score
    hi, lo = np.flatnonzero(is_high), np.flatnonzero(~is_high)
    a1 = assign(cost[:, hi], types, det.types[usable[hi]], gate)
    tracks, dets = [a1.tracks], [usable[hi][a1.detections]]
    if c.two_stage and len(lo) and len(a1.unmatched_tracks):
        rest = a1.unmatched_tracks
        a2 = assign(cost[np.ix_(rest, lo)], types[rest], det.types[usable[lo]], gate[rest])
        tracks.append(rest[a2.tracks])
        dets.append(usable[lo][a2.detections])
    return np.concatenate(tracks), np.concatenate(dets), usable[hi][a1.unmatched_detections]


@pytest.mark.parametrize(
    ("association", "two_stage", "seed"),
    [(AssociationMetric.GIOU, True, 0), (AssociationMetric.GIOU, True, 1),
     (AssociationMetric.GIOU, False, 2), (AssociationMetric.MAHALANOBIS, True, 3),
     (AssociationMetric.MAHALANOBIS, False, 4)],
    ids=["giou two-stage", "giou two-stage other scene", "giou one stage",
         "mahalanobis two-stage", "mahalanobis one stage"],
)
def test_kf_sparse_association_equals_dense_two_stage(association, two_stage, seed):
    config = KalmanConfig(motion_model=MotionModel.CTRA, association=association,
                          two_stage=two_stage, high_score=0.6, low_score=0.2)
    tracker = KalmanTracker(config)
    compared = matched = matched_low = 0
    for frame in _cluttered_segment(seed).frames():
        if tracker.last_micros is not None and len(tracker.life):
            probe = copy.deepcopy(tracker)  # what step() associates: tracks predicted to the frame
            probe._predict((frame.timestamp_micros - tracker.last_micros) * 1e-6)
            det = detections_in_world(frame)
            got = probe._associate(det)
            want = _two_stage_reference(probe, det)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)
            compared += 1
            matched += len(got[0])
            matched_low += int((det.scores[got[1]] < config.high_score).sum())
        tracker.step(frame)
    assert compared > 20 and matched > 100
    assert matched_low > 10 if two_stage else matched_low == 0  # stage 2 ran and matched


def test_lifecycle_record_follows_the_numpy_rules():
    config = LifecycleConfig(min_hits=3, score_decay=0.7, score_smoothing=0.4)
    rng = np.random.default_rng(5)
    life = Lifecycle(config)
    life.birth(rng.integers(1, 3, 30).astype(np.int8), rng.uniform(0.5, 1, 30))
    for det_dtype in (np.float64, np.float32, np.float64):
        before = {k: getattr(life, k).copy() for k in ("hits", "misses", "scores", "confirmed",
                                                      "age")}
        matched = np.sort(rng.choice(len(life), 12, replace=False))
        det_scores = rng.uniform(0, 1, 12).astype(det_dtype)
        life.update(matched, det_scores)
        hit = np.zeros(len(before["hits"]), bool)
        hit[matched] = True
        scores = before["scores"].copy()
        scores[matched] = (config.score_smoothing * scores[matched]
                           + (1.0 - config.score_smoothing) * det_scores)
        scores[~hit] *= config.score_decay
        hits = before["hits"] + hit
        np.testing.assert_array_equal(life.scores, scores)  # bit for bit, float32 input too
        np.testing.assert_array_equal(life.hits, hits)
        np.testing.assert_array_equal(life.misses, np.where(hit, 0, before["misses"] + 1))
        np.testing.assert_array_equal(life.age, before["age"] + 1)
        np.testing.assert_array_equal(life.confirmed, before["confirmed"] | (hits >= 3))
        alive = ~((life.misses > config.max_age) | (~life.confirmed & (life.misses > 0)))
        np.testing.assert_array_equal(life.alive(), alive)
        ids = life.ids[alive]
        keep = life.compact()
        np.testing.assert_array_equal(keep, alive)
        np.testing.assert_array_equal(life.ids, ids)
        assert life.id_str.tolist() == [str(i) for i in ids]
        assert life.hits.dtype == np.int64 and life.types.dtype == np.int8


def test_split_separates_isolated_pairs_from_the_dense_problem():
    """_split's contract, entry by entry: a pair whose track and detection have no other
    candidate is isolated; every other pair goes to one cost matrix over the remaining rows and
    columns (ascending), inadmissible cells set to a constant above any sum of costs."""
    from sttrack.tracking.association import _split

    # track 0 - det 4 alone; tracks 1, 3 and dets 0, 2 share candidates; track 2 has none;
    # det 1 has none; track 4 - det 3 alone
    pairs = [(0, 4, 0.5), (1, 0, 0.25), (1, 2, 1.0), (3, 2, 0.75), (4, 3, -0.5)]
    ei = np.array([p[0] for p in pairs], np.int64)
    ej = np.array([p[1] for p in pairs], np.int64)
    ec = np.array([p[2] for p in pairs])
    single_r, single_c, rest_r, rest_c, sub, sub_ok = _split(ei, ej, ec, 5, 5)
    assert single_r.tolist() == [0, 4] and single_c.tolist() == [4, 3]
    assert rest_r.tolist() == [1, 3] and rest_c.tolist() == [0, 2]
    big = 1e6 + 2.0 * 3.0  # the sum of |cost| is 3
    np.testing.assert_array_equal(sub, [[0.25, 1.0], [big, 0.75]])
    np.testing.assert_array_equal(sub_ok, [[True, True], [False, True]])
    # no dense problem at all: every pair isolated
    single_r, single_c, rest_r, rest_c, sub, sub_ok = _split(ei[[0, 4]], ej[[0, 4]], ec[[0, 4]], 5, 5)
    assert single_r.tolist() == [0, 4] and rest_r.size == 0 and rest_c.size == 0
    assert sub.shape == (0, 0)


def test_a_cost_equal_to_the_gate_is_admissible():
    """The gate is inclusive (documented for assign and assign_pairs): a pair whose cost equals
    it exactly is matched, one a hair above is not."""
    cost = np.array([[0.5, np.inf], [np.inf, np.nextafter(0.5, 1.0)]])
    types = np.ones(2, np.int8)
    got = assign(cost, types, types, 0.5)
    assert got.tracks.tolist() == [0] and got.detections.tolist() == [0]
    pairs = (np.array([0, 1]), np.array([0, 1]), np.array([0.5, np.nextafter(0.5, 1.0)]))
    ti, di = assign_pairs(pairs, types, types, np.full(2, 0.5), np.ones(2, bool), np.ones(2, bool))
    assert ti.tolist() == [0] and di.tolist() == [0]


def test_assignments_compare_and_hash_by_identity():
    """An Assignment holds arrays: == compares identity (a field-wise == of arrays has no truth
    value) and it hashes, so results can be kept in sets or as dict keys."""
    cost = np.array([[0.1, 0.9], [0.8, 0.2]])
    types = np.zeros(2, np.int8)
    first, second = assign(cost, types, types, 1.0), assign(cost, types, types, 1.0)
    assert first == first and first != second
    assert len({first, second}) == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.tracks = second.tracks  # type: ignore[misc]


@pytest.mark.parametrize(("m", "n"), [(0, 0), (0, 3), (3, 0)])
def test_no_tracks_or_no_detections_leave_everything_unmatched(m, n):
    for gate in (1.0, np.ones((m, 1)), np.ones((1, n))):
        got = assign(np.zeros((m, n)), np.zeros(m, np.int8), np.zeros(n, np.int8), gate)
        assert got.tracks.dtype == got.detections.dtype == np.int64
        assert got.tracks.size == got.detections.size == 0
        assert got.unmatched_tracks.tolist() == list(range(m))
        assert got.unmatched_detections.tolist() == list(range(n))
