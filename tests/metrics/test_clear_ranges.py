"""The range breakdown of :func:`sttrack.metrics.clear.clear_counts`: each bin is its own subset.

Every other metric test evaluates with no range bins; an empty bin in the middle of the range
(nothing between 30 and 50 m, say) must not end the breakdown: the bins after it are counted
(mutation testing found ``continue`` -> ``break`` on the empty bin surviving the suite).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sttrack.metrics.clear import MOTA, S_MOTA, clear_counts, float32_cutoffs
from sttrack.metrics.matching import F_NUM_GT

from .helpers import seq_from

CUTOFFS = float32_cutoffs((0.0, 0.5))


def _sequence(gt_bins: list[int], pr_bins: list[int]):
    """Three frames of two objects (a, b) and two tracks (1, 2); track 2 switches to object a in
    the last frame and a false track 3 appears there."""
    frames = [(["a", "b"], [1, 2], {("a", 1): 0.9, ("b", 2): 0.8}),
              (["a", "b"], [1, 2], {("a", 1): 0.9, ("b", 2): 0.7}),
              (["a", "b"], [2, 3], {("a", 2): 0.9})]
    seq = seq_from(frames, scores=[np.array([0.9, 0.4]), np.array([0.9, 0.4]),
                                   np.array([0.9, 0.6])])
    gt = np.array(gt_bins * 3, np.int64)
    pr = np.array(pr_bins * 2 + [pr_bins[1], pr_bins[0]], np.int64)
    return dataclasses.replace(seq, gt_range_bin=gt, pr_range_bin=pr)


@pytest.mark.parametrize(("gt_bins", "pr_bins"), [
    ([0, 2], [0, 2]),
    ([2, 2], [2, 2]),
    ([1, 0], [1, 0]),
], ids=["near and far, middle bin empty", "all far, first two bins empty",
        "all near, last bin empty"])
def test_every_range_bin_is_counted_as_its_own_subset(gt_bins, pr_bins):
    seq = _sequence(gt_bins, pr_bins)
    counts = clear_counts(seq, CUTOFFS, num_range_bins=3)
    np.testing.assert_array_equal(counts[0], clear_counts(seq, CUTOFFS, 0)[0])
    for b in range(3):
        sub = seq.subset(seq.gt_range_bin == b, seq.pr_range_bin == b)
        expected = clear_counts(sub, CUTOFFS, 0)[0] if len(sub.gt_code) + len(sub.pr_code) else 0
        np.testing.assert_array_equal(counts[1 + b], expected, err_msg=f"range bin {b}")
    assert counts[1:, MOTA].sum() > 0 and counts[1:, S_MOTA].sum() > 0
    # every gt is in one bin, so the gts of the bins add up to the whole
    np.testing.assert_array_equal(counts[1:].sum(axis=0)[..., F_NUM_GT], counts[0][..., F_NUM_GT])


def test_large_error_counts_are_summed_per_state():
    """``num_large_errors`` of each state sums that state's three speed bins and nothing else
    (mutants shifting the slice by one field survived: every other test has zeros around it)."""
    from sttrack.metrics.clear import STATES, summarize
    from sttrack.metrics.matching import F_LARGE, NUM_FIELDS

    counts = np.zeros((2, 1, NUM_FIELDS), np.int64)
    counts[:, :, F_NUM_GT] = 10
    counts[:, :, F_LARGE:F_LARGE + 9] = 10 ** np.arange(9)  # a distinct digit per field
    counts[:, :, F_LARGE + 9:] = 7  # fields after the last state's
    result = summarize(counts, (0.0,))
    assert [result["motp_s"][s]["num_large_errors"] for s in STATES] == [111, 111000, 111000000]


def test_mota_curve_is_nan_without_gt():
    """A subset with tracks but no gt (a far range bin with only false tracks) has no MOTA: NaN
    at every cutoff, not 1 - FP (``num_gt > 0`` -> ``>= 0`` survived the suite)."""
    from sttrack.metrics.clear import mota_curve
    from sttrack.metrics.matching import F_FP, NUM_FIELDS

    counts = np.zeros((3, NUM_FIELDS), np.int64)
    counts[:, F_FP] = [3, 1, 0]
    assert np.isnan(mota_curve(counts)).all()
    counts[:, F_NUM_GT] = 4
    np.testing.assert_array_equal(mota_curve(counts), [0.25, 0.75, 1.0])
