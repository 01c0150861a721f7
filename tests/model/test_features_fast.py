"""The compiled feature kernels of the online tracker equal the numpy feature functions (issue 14).

:func:`sttrack.model.features.history_frame_features`, :func:`pair_frame_features`,
:func:`frame_free_rows` and :func:`states_to_world_rows` restate :func:`reference_yaw`,
:func:`write_frame_features`, :func:`frame_free_features` and :func:`states_to_world` (the
definitions training uses) as compiled passes; here both run
on random histories with the rule's edge cases planted, and must agree to the last float32 bit
of the features (one unit in the last place allowed, for a libm that rounds sin/cos differently
from numpy's) and to float64 rounding of the yaws.
"""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.model import features as F
from tests.model.feature_references import history_reference, pair_reference

T, APP = 10, 4


def _histories(m: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(M, T, 13) records, (M, T, C) frame-free features, (M, T) times, (M, T) valid masks."""
    rng = np.random.default_rng(seed)
    boxes = np.concatenate([rng.uniform(-80, 80, (m, T, 3)), rng.uniform(0.3, 12, (m, T, 3)),
                            rng.uniform(-np.pi, np.pi, (m, T, 1))], axis=-1)
    speed = rng.normal(scale=3.0, size=(m, T, 2))
    accel = rng.normal(scale=2.0, size=(m, T, 2))
    rec = F.world_records(boxes.reshape(-1, 7), speed.reshape(-1, 2), accel.reshape(-1, 2),
                          rng.integers(0, 6, m * T), rng.uniform(0, 1, m * T)).reshape(m, T, 13)
    app = rng.normal(size=(m, T, APP)).astype(np.float32)
    app[rng.uniform(size=(m, T)) < 0.2] = np.nan
    valid = rng.uniform(size=(m, T)) < 0.8
    valid[:, 0] = True
    times = -np.cumsum(rng.uniform(0.05, 0.3, (m, T)), axis=1) + 7.0
    # The reference rule's edge cases, one track each.
    rec[0, 0, 7:9] = np.nan  # no detector velocity: course from the displacement
    rec[1, 0, 7:11] = np.nan  # no motion at all
    rec[2, 0, 9:11] = np.nan  # velocity without acceleration
    rec[3, 0, 7:9] = [F.COURSE_MIN_SPEED_MPS, 0.0]  # exactly the course speed
    rec[4, 0, 7:9] = [np.nextafter(F.COURSE_MIN_SPEED_MPS, 0.0), 0.0]  # just below it
    rec[5, 0, 7:9] = np.nan
    rec[5, :, 0:2] = rec[5, 0, 0:2]  # static without velocity: no course
    rec[6, 0, 7:9] = np.nan
    rec[6, :, 0:2] = rec[6, 0, 0:2]
    rec[6, valid[6].nonzero()[0][-1], 0] -= F.COURSE_MIN_DISPLACEMENT_M  # moved exactly 1 m
    valid[7] = False
    valid[7, 0] = True  # a new track: one detection
    rec[8, 0, 6] = np.pi - 1e-12  # headings at the wrap
    rec[9, 0, 6] = -np.pi
    rec[10, 0, 7:9] = -1.5 * np.array([np.cos(rec[10, 0, 6]), np.sin(rec[10, 0, 6])])  # flipped
    rec[11, 0, 7:9] = 0.0  # standing still, velocity given
    rec[11, :, 0:2] = rec[11, 0, 0:2]
    valid[12, 1:] = False
    valid[12, T - 1] = True  # a gap: the oldest slot is the last one
    static = F.frame_free_features(rec, app)
    return rec, static, times, valid


@pytest.mark.parametrize(("m", "t_eff", "seed"),
                         [(40, T, 0), (40, 6, 1), (13, 1, 2), (300, T, 3), (0, T, 4)],
                         ids=["full window", "shorter window", "one slot", "many tracks",
                              "no tracks"])
def test_history_features_equal_the_numpy_functions(m, t_eff, seed):
    rec, static, times, valid = _histories(max(m, 13), seed)
    rec, static, times, valid = rec[:m], static[:m], times[:m], valid[:m]
    got = F.history_frame_features(static, rec, times, valid, t_eff, 7.25)
    want = history_reference(static, rec, times, valid, t_eff, 7.25)
    for g, w, name in zip(got, want, ("features", "dt", "origin", "yaw"), strict=True):
        assert g.shape == w.shape and g.dtype == w.dtype, name
    np.testing.assert_array_max_ulp(got[0], want[0], maxulp=1)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[2], want[2])
    np.testing.assert_allclose(got[3], want[3], rtol=0, atol=1e-12)


def test_history_edge_cases_take_each_branch():
    """The planted tracks do reach the rule's branches (else the test above proves little)."""
    rec, static, times, valid = _histories(13, 0)
    yaw = F.history_frame_features(static, rec, times, valid, T, 7.25)[3]
    heading = rec[:, 0, 6]
    flipped = np.abs(np.angle(np.exp(1j * (yaw - heading)))) > 1.0
    assert flipped[10] and not flipped[5] and not flipped[11]
    assert np.all((yaw >= -np.pi) & (yaw < np.pi))


@pytest.mark.parametrize("dt", [0.1, 0.0, 1e-3], ids=["next frame", "same time", "tiny step"])
def test_pair_features_equal_the_numpy_functions(dt):
    rec, static, _, valid = _histories(30, 5)
    rng = np.random.default_rng(6)
    det_rec, det_static = rec[:, 0], static[:, 0]
    origin = rng.uniform(-80, 80, (12, 3))
    yaw = rng.uniform(-np.pi, np.pi, 12)
    rows = np.sort(rng.integers(0, 12, 50))
    cols = rng.integers(0, 30, 50)
    got = F.pair_frame_features(det_static, det_rec, cols, rows, dt, origin, yaw)
    want = pair_reference(det_static, det_rec, cols, rows, dt, origin, yaw)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_array_max_ulp(got, want, maxulp=1)
    empty = F.pair_frame_features(det_static, det_rec, cols[:0], rows[:0], dt, origin, yaw)
    assert empty.shape == (0, det_static.shape[1])


def test_frame_free_rows_equal_the_numpy_function():
    rec, _, _, _ = _histories(40, 7)
    rec = rec.reshape(-1, 13).copy()
    rng = np.random.default_rng(8)
    app = rng.normal(size=(len(rec), APP)).astype(np.float32)
    app[::7] = np.nan  # absent embeddings
    app[3, 1] = np.inf  # one non-finite component is absent too
    rec[0, 3:6] = [1e-3, 1e-4, 0.0]  # sizes at and below the log floor
    rec[1, 3] = np.nan
    rec[2, 11], rec[4, 11], rec[5, 11] = -1.0, 9.0, 4.0  # types outside 0..4 are clipped
    got = F.frame_free_rows(rec, app)
    want = F.frame_free_features(rec, app)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_array_max_ulp(got, want, maxulp=1)
    none = F.frame_free_rows(rec, np.zeros((len(rec), 0), np.float32))
    np.testing.assert_array_equal(none, F.frame_free_features(rec, np.zeros((len(rec), 0))))


def test_states_to_world_rows_equal_the_numpy_function():
    rng = np.random.default_rng(9)
    states = rng.normal(scale=5.0, size=(50, 6))
    origin = rng.uniform(-100, 100, (50, 3))
    yaw = rng.uniform(-np.pi, np.pi, 50)
    yaw[:3] = [0.0, -np.pi, np.pi / 2]
    got = F.states_to_world_rows(states, origin, yaw)
    np.testing.assert_array_equal(got, F.states_to_world(states, origin, yaw))
