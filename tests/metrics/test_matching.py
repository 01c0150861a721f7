"""One case per rule of DESIGN §5's matching, on explicit similarity matrices."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.metrics.clear import best_cutoff_index, clear_counts, float32_cutoffs
from sttrack.metrics.matching import max_weight_matching

from .helpers import counts_of, seq_from

A, B, C = "A", "B", "C"

RULES = [
    ("keep previous over a better alternative",
     [([A], [1], {(A, 1): 0.6}), ([A], [1, 2], {(A, 1): 0.6, (A, 2): 0.95})],
     {"matches": 2, "fp": 1, "miss": 0, "mismatch": 0}),
    ("single id switch",
     [([A], [1], {(A, 1): 0.9}), ([A], [2], {(A, 2): 0.9})],
     {"matches": 2, "fp": 0, "miss": 0, "mismatch": 1}),
    ("switch back counts again",
     [([A], [1], {(A, 1): 0.9}), ([A], [2], {(A, 2): 0.9}), ([A], [1], {(A, 1): 0.9})],
     {"matches": 3, "mismatch": 2}),
    ("gt eviction counts 2",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}), ([B], [1], {(B, 1): 0.9})],
     {"matches": 3, "fp": 0, "miss": 0, "mismatch": 2}),
    ("no eviction when the old gt is present but unmatched",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}), ([A, B], [1], {(B, 1): 0.9})],
     {"matches": 3, "fp": 0, "miss": 1, "mismatch": 1}),
    ("pred taken by a new gt, no memory for it",
     [([A], [1], {(A, 1): 0.9}), ([C], [1], {(C, 1): 0.9})],
     {"matches": 2, "mismatch": 1}),
    ("memory across a gap keeps the old pair",
     [([A], [1], {(A, 1): 0.6}), ([], [1], {}), ([A], [1, 2], {(A, 1): 0.6, (A, 2): 0.9})],
     {"matches": 2, "fp": 2, "mismatch": 0}),
    ("memory across a gap, new pred is a switch",
     [([A], [1], {(A, 1): 0.9}), ([A], [], {}), ([A], [2], {(A, 2): 0.9})],
     {"matches": 2, "miss": 1, "mismatch": 1}),
    ("memory forgets a gt whose pred was taken",
     [([A], [1], {(A, 1): 0.9}), ([B], [1], {(B, 1): 0.9}),
      ([A, B], [1, 2], {(A, 1): 0.9, (B, 1): 0.9, (A, 2): 0.8})],
     # frame 1 evicts A (+1); frame 2: B keeps 1, A's pair was forgotten, so A-2 is new.
     {"matches": 4, "mismatch": 1}),
    ("hungarian maximises the sum of IoU",
     [([A, B], [1, 2], {(A, 1): 0.9, (A, 2): 0.8, (B, 1): 0.8})],
     {"matches": 2, "fp": 0, "miss": 0}),
    ("pairs below the threshold never match",
     [([A], [1], {(A, 1): 0.49})],
     {"matches": 0, "fp": 1, "miss": 1}),
    ("similarity exactly at the threshold matches",
     [([A], [1], {(A, 1): 0.5})],
     {"matches": 1, "fp": 0, "miss": 0}),
    ("kept pair that can no longer match is re-matched",
     [([A], [1], {(A, 1): 0.9}), ([A], [1, 2], {(A, 1): 0.3, (A, 2): 0.9})],
     {"matches": 2, "fp": 1, "mismatch": 1}),
    ("empty frames",
     [([], [], {}), ([A], [1], {(A, 1): 0.9}), ([], [], {})],
     {"num_gt": 1, "matches": 1, "fp": 0, "miss": 0}),
    ("no predictions at all",
     [([A, B], [], {}), ([A], [], {})],
     {"num_gt": 3, "matches": 0, "fp": 0, "miss": 3, "mismatch": 0}),
    ("swap of two pairs counts 2",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}),
      ([A, B], [1, 2], {(A, 2): 0.9, (B, 1): 0.9})],
     {"matches": 4, "mismatch": 2}),
]


@pytest.mark.parametrize(("frames", "expected"), [r[1:] for r in RULES], ids=[r[0] for r in RULES])
def test_matching_rules(frames, expected):
    got = counts_of(seq_from(frames))
    for key, value in expected.items():
        assert got[key] == value, key


def test_cutoff_ties_pick_the_lower_cutoff():
    # FP at score 0.3, TP at 0.6: MOTA 0 up to 0.30, 1 from 0.31 to 0.60, then 0 (a miss).
    frames = [([A], [1, 2], {(A, 1): 0.9})]
    seq = seq_from(frames, scores=[np.array([0.6, 0.3])])
    cutoffs = tuple(round(i / 100, 2) for i in range(101))
    counts = clear_counts(seq, float32_cutoffs(cutoffs), 0)[0, 0]
    assert cutoffs[best_cutoff_index(counts)] == 0.31


def test_score_equal_to_cutoff_is_used():
    seq = seq_from([([A], [1], {(A, 1): 0.9})], scores=[np.array([np.float32(0.01)])])
    assert counts_of(seq, cutoff=0.01)["matches"] == 1
    assert counts_of(seq, cutoff=0.02)["matches"] == 0


@pytest.mark.parametrize(("weights", "expected"), [
    (np.array([[0.9, 0.8], [0.8, 0.0]]), [1, 0]),
    (np.array([[0.9], [0.95], [0.1]]), [-1, 0, -1]),
    (np.array([[0.0, 0.0]]), [-1]),
    (np.zeros((0, 3)), []),
], ids=["swap beats greedy", "more rows than columns", "no positive weight", "no rows"])
def test_max_weight_matching(weights, expected):
    assert list(max_weight_matching(weights)) == expected


def test_max_weight_matching_agrees_with_scipy():
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(1)
    for _ in range(50):
        w = rng.uniform(0, 1, (rng.integers(1, 7), rng.integers(1, 7)))
        w[rng.uniform(size=w.shape) < 0.4] = 0.0
        got = max_weight_matching(w)
        r, c = linear_sum_assignment(w, maximize=True)
        assert sum(w[i, got[i]] for i in range(len(got)) if got[i] >= 0) == pytest.approx(
            w[r, c].sum())


def test_frame_edges_hold_every_pair_with_positive_iou():
    rng = np.random.default_rng(4)
    n_g, n_p, frames = 30, 35, 3
    gb = np.column_stack([rng.uniform(-15, 15, (n_g * frames, 2)), rng.normal(0, 0.2, n_g * frames),
                          rng.uniform(0.5, 5, (n_g * frames, 3)), rng.uniform(-4, 4, n_g * frames)])
    pb = np.column_stack([rng.uniform(-15, 15, (n_p * frames, 2)), rng.normal(0, 0.2, n_p * frames),
                          rng.uniform(0.5, 5, (n_p * frames, 3)), rng.uniform(-4, 4, n_p * frames)])
    g_off = np.arange(frames + 1, dtype=np.int64) * n_g
    p_off = np.arange(frames + 1, dtype=np.int64) * n_p
    e_off = _assert_edges_are_the_dense_iou(g_off, gb, p_off, pb)
    assert np.all(np.diff(e_off) > 5)


def _assert_edges_are_the_dense_iou(g_off, gb, p_off, pb):
    """frame_edges holds exactly the pairs of positive 3D IoU of each frame, sorted by gt row,
    then pred row; returns its frame offsets."""
    from sttrack.geometry.iou import bev_corners, iou_3d
    from sttrack.metrics.matching import frame_edges

    e_off, eg, ep, iou = frame_edges(g_off, gb, bev_corners(gb), p_off, pb, bev_corners(pb))
    for f in range(len(g_off) - 1):
        want = iou_3d(gb[g_off[f]:g_off[f + 1]], pb[p_off[f]:p_off[f + 1]])
        got = np.zeros_like(want)
        sl = slice(e_off[f], e_off[f + 1])
        got[eg[sl] - g_off[f], ep[sl] - p_off[f]] = iou[sl]
        np.testing.assert_allclose(got, want, atol=1e-12)
        assert (want > 0).sum() == e_off[f + 1] - e_off[f]
        assert np.all(np.diff(eg[sl] * len(pb) + ep[sl]) > 0)  # by gt row, then by pred row
    return e_off


def test_frame_edges_find_small_boxes_that_overlap_at_a_corner():
    """Two 0.6 m squares 0.82 m apart on their diagonal overlap in a 2 cm corner: their
    circumscribed radii (0.424 m each) must come from the length and the width, squared; for
    boxes under 1 m any other power shrinks the search radius below the distance."""
    from sttrack.geometry.iou import bev_corners, iou_3d
    from sttrack.metrics.matching import frame_edges

    d = 0.82 / np.sqrt(2.0)
    gb = np.array([[0.0, 0.0, 0.0, 0.6, 0.6, 1.7, 0.0]])
    pb = np.array([[d, d, 0.0, 0.6, 0.6, 1.7, 0.0]])
    off = np.array([0, 1], np.int64)
    e_off, eg, ep, iou = frame_edges(off, gb, bev_corners(gb), off, pb, bev_corners(pb))
    assert iou_3d(gb, pb)[0, 0] > 0
    assert e_off.tolist() == [0, 1] and iou.tolist() == pytest.approx([iou_3d(gb, pb)[0, 0]])


def test_frame_edges_of_a_crowd_outgrow_their_first_buffer():
    """A frame of 20 x 20 overlapping boxes has 400 pairs, more than the segment's 80 boxes the
    edge buffers start with, after a sparse frame whose edges the growth must carry over."""
    rng = np.random.default_rng(8)
    n = 20

    def boxes(centre_sd):
        return np.column_stack([rng.normal(0, centre_sd, (n, 2)), np.zeros(n),
                                rng.uniform(2, 3, (n, 3)), rng.uniform(-3, 3, n)])

    gb = np.vstack([boxes(20.0), boxes(0.2)])
    pb = np.vstack([boxes(20.0), boxes(0.2)])
    off = np.array([0, n, 2 * n], np.int64)
    e_off = _assert_edges_are_the_dense_iou(off, gb, off, pb)
    assert e_off[2] - e_off[1] == n * n > len(gb) + len(pb)
    assert e_off[1] > 0  # the sparse frame has pairs to carry over


# GT eviction where the matching is not a lone pair: a gt or a pred of the frame has two
# can-match partners, so the pair goes through the full per-cutoff matching (issue 16).
MULTI_CANDIDATE_EVICTION = [
    ("old gt present: a swap next to a spare pred is 2 mismatches, not 3",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}),
      ([A, B], [1, 2, 3], {(A, 2): 0.9, (A, 3): 0.6, (B, 1): 0.9})],
     {"matches": 4, "fp": 1, "miss": 0, "mismatch": 2}),
    ("old gt absent: the taken pred's gt is evicted",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}), ([B], [1, 3], {(B, 1): 0.9, (B, 3): 0.6})],
     {"matches": 3, "fp": 1, "miss": 0, "mismatch": 2}),
    ("two gts, two preds: one absent old gt evicted, one present not",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}),
      ([B, C], [1, 2], {(B, 1): 0.9, (C, 1): 0.6, (C, 2): 0.8, (B, 2): 0.3})],
     {"matches": 4, "fp": 0, "miss": 0, "mismatch": 2}),
    ("evicted gt returns: its pred is taken again, an eviction each time",
     [([A], [1], {(A, 1): 0.9}), ([B], [1, 2], {(B, 1): 0.9, (B, 2): 0.6}),
      ([A], [1, 3], {(A, 1): 0.9, (A, 3): 0.8})],
     {"matches": 3, "fp": 2, "miss": 0, "mismatch": 2}),
    ("the kept pair of a multi-candidate frame is no eviction",
     [([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}),
      ([A], [1, 2], {(A, 1): 0.6, (A, 2): 0.9})],
     {"matches": 3, "fp": 1, "miss": 0, "mismatch": 0}),
]


@pytest.mark.parametrize(("frames", "expected"), [r[1:] for r in MULTI_CANDIDATE_EVICTION],
                         ids=[r[0] for r in MULTI_CANDIDATE_EVICTION])
def test_gt_eviction_with_multiple_candidates(frames, expected):
    seq = seq_from(frames)
    # The last frame has a gt or a pred with two can-match partners (not an isolated pair).
    f = seq.num_frames - 1
    ok = slice(seq.edge_off[f], seq.edge_off[f + 1])
    gts, preds = seq.edge_gt[ok][seq.edge_ok[ok]], seq.edge_pr[ok][seq.edge_ok[ok]]
    assert np.bincount(gts).max() > 1 or np.bincount(preds).max() > 1
    got = counts_of(seq)
    assert {k: got[k] for k in expected} == expected


def test_eviction_needs_the_old_gt_absent_not_merely_uncounted():
    """A gt above the evaluated level is still in the frame: taking its pred is no eviction."""
    import dataclasses

    seq = seq_from([([A, B], [1, 2], {(A, 1): 0.9, (B, 2): 0.9}),
                    ([A, B], [1, 3], {(B, 1): 0.9, (B, 3): 0.6})])
    counted = np.ones(len(seq.gt_code), bool)
    counted[2] = False  # A in frame 1: unmatched and above the level
    got = counts_of(dataclasses.replace(seq, gt_counts=counted))
    assert got == {"num_gt": 3, "matches": 3, "fp": 1, "miss": 0, "mismatch": 1}


def _cutoff_edge_sequence():
    """Scores equal to cutoffs on every path of the sweep: a multi-candidate frame, a kept pair
    in a multi-candidate frame, and a repeated id whose first row passes only the lower cutoff.

    f0: A with preds 1 (IoU 0.9) and 2 (0.6), both scored 0.37.
    f1: A with preds 1 (0.6, kept from memory) and 3 (0.9), both 0.37.
    f2: A with two rows of id 1 (the first, far, scored 0.2; the second 0.6 on A, 0.37) and
        pred 4 (0.9 on A, 0.37).
    """
    from sttrack.metrics.sequence import ClassSequence

    frames = [([A], [1, 2], np.array([[0.9, 0.6]])),
              ([A], [1, 3], np.array([[0.6, 0.9]])),
              ([A], [1, 1, 4], np.array([[0.0, 0.6, 0.9]]))]
    scores = [np.array([0.37, 0.37]), np.array([0.37, 0.37]), np.array([0.2, 0.37, 0.37])]
    return ClassSequence.from_similarity(frames, 0.5, scores)


def test_a_score_equal_to_a_cutoff_passes_it_on_every_path():
    from sttrack.metrics.matching import F_FP, F_MATCHES, F_MISMATCH, F_MISS, F_NUM_GT

    seq = _cutoff_edge_sequence()
    counts = clear_counts(seq, float32_cutoffs((0.0, 0.2, 0.37, 0.38)), 0)[0, 0]
    got = [tuple(int(x) for x in row[[F_NUM_GT, F_MATCHES, F_FP, F_MISS, F_MISMATCH]])
           for row in counts]
    assert got == [
        (3, 3, 3, 0, 1),  # 0.00: f2's first row of id 1 is used (an FP), A takes pred 4
        (3, 3, 3, 0, 1),  # 0.20: the same (0.2 passes 0.2; the second row still waits)
        (3, 3, 3, 0, 0),  # 0.37: every 0.37 passes; f2's second row of id 1 keeps A's pair
        (3, 0, 0, 3, 0),  # 0.38: nothing passes
    ]


def test_identity_counts_use_the_preds_at_their_score():
    from sttrack.metrics.identity import identity_counts

    seq = _cutoff_edge_sequence()
    alphas = np.array([0.5])
    assert identity_counts(seq, 0.37, alphas)[0].tolist() == [3, 0, 3]  # A <-> 1 in 3 frames
    assert identity_counts(seq, 0.2, alphas)[0].tolist() == [2, 1, 4]  # f2 uses the far row
    assert identity_counts(seq, 0.38, alphas)[0].tolist() == [0, 3, 0]
