"""Boundaries of the Kalman tracker that mutation testing found unguarded.

- ``KalmanConfig``: ``low_score == high_score`` (no second stage band) is a valid setting;
- ``_flip_delta_scalar``, the compiled per-heading :func:`flip_delta`, promises the same bits as
  the numpy version (the compiled association and update paths must agree with it exactly):
  ``(d + pi) % 2 pi - pi`` and ``(d - pi) % 2 pi - pi`` are equal in exact arithmetic only.
"""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.tracking.kalman import KalmanConfig, _flip_delta_scalar, flip_delta


@pytest.mark.parametrize(("low", "high", "valid"), [
    (0.5, 0.5, True), (0.0, 0.0, True), (1.0, 1.0, True), (0.1, 0.5, True),
    (0.6, 0.5, False), (-0.1, 0.5, False), (0.1, 1.1, False),
], ids=["equal", "both 0", "both 1", "shipped-like", "low above high", "low below 0",
        "high above 1"])
def test_score_thresholds_accepted_iff_ordered_in_unit_interval(low, high, valid):
    if valid:
        cfg = KalmanConfig(low_score=low, high_score=high)
        assert (cfg.low_score, cfg.high_score) == (low, high)
    else:
        with pytest.raises(ValueError, match="low_score"):
            KalmanConfig(low_score=low, high_score=high)


def test_compiled_flip_delta_has_the_bits_of_the_numpy_one():
    rng = np.random.default_rng(16)
    yaw = np.concatenate([rng.uniform(-np.pi, np.pi, 5000), rng.uniform(-10.0, 10.0, 5000),
                          [0.0, np.pi, -np.pi, 0.5 * np.pi, -0.5 * np.pi]])
    reference = np.concatenate([rng.uniform(-np.pi, np.pi, 10000),
                                [np.pi, 0.0, np.pi, -0.5 * np.pi, 0.5 * np.pi]])
    expected = flip_delta(yaw, reference)
    got = np.array([_flip_delta_scalar(y, r) for y, r in zip(yaw, reference, strict=True)])
    assert np.array_equal(got, expected), f"{np.sum(got != expected)} of {len(got)} differ"
