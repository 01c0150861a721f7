"""The KF tracker on synthetic trajectories: convergence, flips, ego motion, life cycle."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sttrack.data.io import BoxTable, Frame
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.tracking.base import track_segment
from sttrack.tracking.kalman import (
    AssociationMetric,
    ClassParams,
    KalmanConfig,
    KalmanTracker,
    MotionModel,
    linear_transition,
)
from sttrack.tracking.lifecycle import LifecycleConfig
from sttrack.tracking.state_head import StateHeadTracker

from .synth import segment_from_world, to_world_motion, trajectory


def _cfg(**kw):
    return KalmanConfig(**kw)


@pytest.mark.parametrize(
    ("model", "assoc", "v", "a", "v_tol", "a_tol"),
    [
        (MotionModel.CA, AssociationMetric.GIOU, (10.0, 2.0), (0.0, 0.0), 0.3, 0.3),
        (MotionModel.CA, AssociationMetric.GIOU, (5.0, 0.0), (2.0, -1.0), 0.3, 0.3),
        (MotionModel.CA, AssociationMetric.MAHALANOBIS, (5.0, 0.0), (2.0, -1.0), 0.3, 0.3),
        (MotionModel.CV, AssociationMetric.GIOU, (10.0, 2.0), (0.0, 0.0), 0.2, 1e-9),
        (MotionModel.CTRA, AssociationMetric.GIOU, (10.0, 2.0), (0.0, 0.0), 0.3, 0.3),
        (MotionModel.CTRA, AssociationMetric.GIOU, (5.0, 0.0), (2.0, 0.0), 0.3, 0.4),
    ],
    ids=["ca on cv", "ca on ca", "ca mahalanobis on ca", "cv on cv", "ctra on cv", "ctra on ca"],
)
def test_state_converges_to_truth(model, assoc, v, a, v_tol, a_tol):
    frames = 60
    truth = trajectory(frames, 20.0, 5.0, *v, *a)
    seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=8.0,
                             ego_yaw_rate=0.05, noise_m=0.05)
    tracker = KalmanTracker(_cfg(motion_model=model, association=assoc))
    tracks, ms = track_segment(tracker, seg)
    assert len(ms) == frames
    assert len(set(tracks.object_ids)) == 1  # one track for one object, never switched
    assert len(tracks) == frames
    _, speed, accel = to_world_motion(seg, tracks)
    t = np.arange(frames) * 0.1
    v_true = np.array(v) + np.outer(t, a)
    last = slice(-10, None)
    np.testing.assert_allclose(speed[last], v_true[last], atol=v_tol)
    np.testing.assert_allclose(accel[last], np.broadcast_to(a, (10, 2)), atol=max(a_tol, 1e-9))
    assert np.allclose(speed[0], 0.0) and np.allclose(accel[0], 0.0)  # a new track starts at rest


def test_linear_transition_is_time_aware():
    f, q = linear_transition(0.2, MotionModel.CA)
    s = np.array([0.0, 0.0, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(f @ s, [0.2 + 0.5 * 3 * 0.04, 0.4 + 0.5 * 4 * 0.04,
                                       1.6, 2.8, 3.0, 4.0])
    assert q[4, 4] == pytest.approx(0.2) and q[0, 0] == pytest.approx(0.2**5 / 20)
    f_cv, _ = linear_transition(0.2, MotionModel.CV)
    assert (f_cv @ s)[4:].tolist() == [0.0, 0.0]


def test_irregular_timestamps_use_real_dt():
    frames = 40
    truth = trajectory(frames, 10.0, 0.0, 10.0, 0.0)
    seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=0.0)
    # drop every other frame after 10: dt doubles, the filter must still see 10 m/s
    keep = np.r_[np.arange(10), np.arange(10, frames, 2)]
    seg2 = dataclasses.replace(
        seg, timestamps_micros=seg.timestamps_micros[keep], world_from_vehicle=seg.world_from_vehicle[keep],
        detections=seg.detections.take(np.isin(seg.detections.timestamps_micros,
                                               seg.timestamps_micros[keep])))
    tracks, _ = track_segment(KalmanTracker(), seg2)
    _, speed, _ = to_world_motion(seg2, tracks)
    np.testing.assert_allclose(speed[-5:], [[10.0, 0.0]] * 5, atol=0.2)
    assert len(set(tracks.object_ids)) == 1


def test_heading_flips_are_corrected():
    frames = 30
    truth = trajectory(frames, 15.0, 3.0, 0.0, 0.0)
    truth[:, 6] = 0.4
    seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=0.0)
    det = seg.detections
    flipped = det.boxes.copy()
    flipped[1::3, 6] = np.mod(flipped[1::3, 6] + 2 * np.pi, 2 * np.pi) - np.pi  # 180° flips
    seg = dataclasses.replace(seg, detections=dataclasses.replace(det, boxes=flipped))
    tracks, _ = track_segment(KalmanTracker(), seg)
    assert len(set(tracks.object_ids)) == 1
    np.testing.assert_allclose(tracks.boxes[:, 6], 0.4, atol=1e-9)


def test_parked_car_stays_still_while_ego_drives():
    frames = 50
    truth = trajectory(frames, 30.0, 4.0, 0.0, 0.0)
    seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=15.0,
                             ego_yaw_rate=0.2, noise_m=0.05, seed=3)
    tracks, _ = track_segment(KalmanTracker(), seg)
    boxes_w, speed, accel = to_world_motion(seg, tracks)
    assert len(set(tracks.object_ids)) == 1
    np.testing.assert_allclose(boxes_w[5:, :2], truth[5:, :2], atol=0.1)
    assert np.abs(speed[10:]).max() < 0.3  # after the filter's warm-up
    assert np.hypot(*speed[-10:].T).max() < 0.15
    # in the vehicle frame the car moves (ego drives at 15 m/s), but its written speed is ~0
    assert np.ptp(tracks.boxes[:, 0]) > 20.0
    assert np.abs(tracks.speed[10:]).max() < 0.3


def _lifecycle_segment(present):
    frames = len(present)
    truth = trajectory(frames, 10.0, 0.0, 0.0, 0.0)
    return segment_from_world(truth[:, None], np.array([2], np.int8), ego_speed=0.0,
                              present=np.asarray(present)[:, None])


@pytest.mark.parametrize(
    ("present", "written"),
    [
        ([1, 1, 1, 0, 0, 1, 1], [1, 1, 1, 1, 1, 1, 1]),  # short gap: coast, same id
        ([1, 1, 1, 0, 0, 0, 0], [1, 1, 1, 1, 1, 0, 0]),  # coast max_coast_output=2, then silent
        ([0, 0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0]),  # one detection: never confirmed
        ([0, 0, 0, 1, 1, 1, 0], [0, 0, 0, 0, 1, 1, 1]),  # confirmed at its second hit
    ],
    ids=["short gap coasts", "coast limit", "single detection", "min hits"],
)
def test_lifecycle_in_tracker(present, written):
    cfg = _cfg(lifecycle=LifecycleConfig(min_hits=2, max_age=3, max_coast_output=2))
    seg = _lifecycle_segment(present)
    tracks, _ = track_segment(KalmanTracker(cfg), seg)
    idx = np.searchsorted(seg.timestamps_micros, tracks.timestamps_micros)
    got = np.bincount(idx, minlength=len(present)).tolist()
    assert got == written
    assert len(set(tracks.object_ids)) <= 1


def test_track_dies_after_max_age_and_new_id_starts():
    cfg = _cfg(lifecycle=LifecycleConfig(min_hits=1, max_age=1, max_coast_output=1))
    seg = _lifecycle_segment([1, 1, 0, 0, 0, 1, 1])
    tracks, _ = track_segment(KalmanTracker(cfg), seg)
    assert tracks.object_ids.tolist() == ["0", "0", "0", "1", "1"]


def test_coasted_score_decays():
    cfg = _cfg(lifecycle=LifecycleConfig(min_hits=1, max_age=3, max_coast_output=3,
                                         score_decay=0.5))
    seg = _lifecycle_segment([1, 1, 0, 0])
    tracks, _ = track_segment(KalmanTracker(cfg), seg)
    np.testing.assert_allclose(tracks.scores, [0.9, 0.9, 0.45, 0.225], rtol=1e-6)


def test_second_stage_keeps_track_alive_with_low_scores():
    frames = 8
    truth = trajectory(frames, 10.0, 0.0, 0.0, 0.0)
    scores = np.full((frames, 1), 0.3)
    scores[:3] = 0.9
    for two_stage, expected in ((True, frames), (False, 3 + 2)):
        cfg = _cfg(two_stage=two_stage, high_score=0.5, low_score=0.1,
                   lifecycle=LifecycleConfig(min_hits=1, max_age=2, max_coast_output=2))
        seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=0.0,
                                 scores=scores)
        tracks, _ = track_segment(KalmanTracker(cfg), seg)
        assert len(tracks) == expected, two_stage
        assert len(set(tracks.object_ids)) == 1


def test_two_crossing_objects_keep_ids_and_classes_never_mix():
    frames = 40
    a = trajectory(frames, 0.0, -1.5, 8.0, 0.0)
    b = trajectory(frames, 32.0, 1.5, -8.0, 0.0)
    c = trajectory(frames, 16.0, 0.0, 0.0, 0.0, size=(0.8, 0.8, 1.8))  # a pedestrian in between
    seg = segment_from_world(np.stack([a, b, c], 1), np.array([1, 1, 2], np.int8),
                             ego_speed=0.0, noise_m=0.05)
    tracks, _ = track_segment(KalmanTracker(), seg)
    ids_by_type = {t: set(tracks.object_ids[tracks.types == t]) for t in (1, 2)}
    assert len(ids_by_type[1]) == 2 and len(ids_by_type[2]) == 1
    assert not ids_by_type[1] & ids_by_type[2]
    # each vehicle id stays on its own side of the road (y sign)
    for oid in ids_by_type[1]:
        assert len(set(np.sign(tracks.boxes[tracks.object_ids == oid, 1]).tolist())) == 1


def test_deterministic():
    frames = 20
    rng = np.random.default_rng(1)
    trajs = [trajectory(frames, *rng.uniform(5, 40, 2), *rng.uniform(-5, 5, 2)) for _ in range(6)]
    seg = segment_from_world(np.stack(trajs, 1), np.array([1] * 6, np.int8), noise_m=0.2)
    t1, _ = track_segment(KalmanTracker(), seg)
    t2, _ = track_segment(KalmanTracker(), seg)
    tracker = KalmanTracker()
    track_segment(tracker, seg)
    t3, _ = track_segment(tracker, seg)  # reset between segments restarts ids
    for t in (t2, t3):
        assert t.object_ids.tolist() == t1.object_ids.tolist()
        np.testing.assert_array_equal(t.boxes, t1.boxes)
        np.testing.assert_array_equal(t.speed, t1.speed)


def _frame(boxes, types, ts, scores=None):
    n = len(boxes)
    det = BoxTable.from_columns(TableKind.DETECTIONS, np.full(n, ts), np.asarray(boxes, float).reshape(n, 7),
                                np.asarray(types, np.int8), scores=scores)
    return Frame("s", 0, ts, np.eye(4), det, None)


BOX = [10.0, 0.0, 1.0, 4.0, 2.0, 1.5, 0.0]


@pytest.mark.parametrize(
    ("boxes", "types", "n_out"),
    [
        ([BOX, [np.nan, 0, 1, 4, 2, 1.5, 0]], [1, 1], 1),
        ([BOX, BOX], [1, 3], 1),
        ([BOX], [0], 0),
        ([], [], 0),
    ],
    ids=["nan box ignored", "sign ignored", "unknown type ignored", "empty frame"],
)
def test_bad_detections_are_ignored(boxes, types, n_out):
    tracker = KalmanTracker()
    out = tracker.step(_frame(boxes, types, 1000))
    assert len(out) == n_out  # the first frame's tracks are confirmed at once
    assert np.isfinite(out.boxes).all()
    out2 = tracker.step(_frame(boxes, types, 101_000))
    assert len(out2) == n_out


def test_timestamps_going_backwards_raise_input_error():
    tracker = KalmanTracker()
    tracker.step(_frame([BOX], [1], 200_000))
    with pytest.raises(InputError, match="strictly increasing"):
        tracker.step(_frame([BOX], [1], 100_000))


def test_single_frame_segment():
    seg = _lifecycle_segment([1])
    tracks, ms = track_segment(KalmanTracker(), seg)
    assert len(tracks) == 1 and len(ms) == 1
    assert tracks.speed.tolist() == [[0.0, 0.0]]


def test_state_head_reports_detector_motion():
    frames = 10
    truth = trajectory(frames, 10.0, 0.0, 3.0, 0.0)
    det_speed = np.tile([[[2.5, 0.5]]], (frames, 1, 1))
    det_speed[4] = np.nan  # a null estimate counts as 0
    seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=5.0,
                             ego_yaw_rate=0.3, det_speed_world=det_speed)
    sh, _ = track_segment(StateHeadTracker(), seg)
    kf, _ = track_segment(KalmanTracker(), seg)
    assert sh.object_ids.tolist() == kf.object_ids.tolist()
    np.testing.assert_array_equal(sh.boxes, kf.boxes)  # same association and box filter
    _, speed, accel = to_world_motion(seg, sh)
    expected = np.tile([2.5, 0.5], (frames, 1))
    expected[4] = 0.0
    np.testing.assert_allclose(speed, expected, atol=1e-9)
    np.testing.assert_allclose(accel, 0.0, atol=1e-12)


def test_compiled_filters_match_the_reference_algebra():
    from sttrack.tracking.kalman import (
        _axis_predict,
        _axis_update,
        _ctra_predict_inplace,
        _ctra_update_inplace,
        ctra_predict,
        kalman_update,
    )

    rng = np.random.default_rng(0)
    m = 7
    a = rng.normal(size=(m, 6, 6))
    cov = a @ a.transpose(0, 2, 1) + np.eye(6)
    state = rng.normal(size=(m, 6))
    q, q_yaw = rng.uniform(0.1, 2, m), rng.uniform(0.1, 2, m)
    ref_s, ref_c = ctra_predict(state, cov, 0.1, q, q_yaw)
    s2, c2 = state.copy(), cov.copy()
    _ctra_predict_inplace(s2, c2, 0.1, q, q_yaw)
    np.testing.assert_allclose(s2, ref_s, atol=1e-12)
    np.testing.assert_allclose(c2, ref_c, atol=1e-10)
    idx = np.array([1, 4, 6])
    meas = rng.normal(size=(3, 3))
    var = rng.uniform(0.1, 1, (3, 3))
    ref_s, ref_c = kalman_update(s2[idx], c2[idx], meas, (0, 1, 2), var, angle_col=2)
    _ctra_update_inplace(s2, c2, idx, meas, var)
    np.testing.assert_allclose(s2[idx, :2], ref_s[:, :2], atol=1e-10)
    np.testing.assert_allclose(np.cos(s2[idx, 2]), np.cos(ref_s[:, 2]), atol=1e-10)
    np.testing.assert_allclose(c2[idx], ref_c, atol=1e-10)
    # per-axis CA: block-diagonal covariance, same as the dense algebra
    f, q_unit = linear_transition(0.1, MotionModel.CA)
    cov = np.zeros((m, 6, 6))
    for axis in (0, 1):
        ix = np.array([axis, axis + 2, axis + 4])
        b = rng.normal(size=(m, 3, 3))
        cov[:, ix[:, None], ix[None, :]] = b @ b.transpose(0, 2, 1) + np.eye(3)
    state = rng.normal(size=(m, 6))
    ref_s = state @ f.T
    ref_c = f @ cov @ f.T + q[:, None, None] * q_unit
    ax = np.array([0, 2, 4])
    _axis_predict(state, cov, f[np.ix_(ax, ax)].copy(), q_unit[np.ix_(ax, ax)].copy(), q)
    np.testing.assert_allclose(state, ref_s, atol=1e-12)
    np.testing.assert_allclose(cov, ref_c, atol=1e-10)
    meas = rng.normal(size=(3, 2))
    var = rng.uniform(0.1, 1, 3)
    ref_s, ref_c = kalman_update(state[idx], cov[idx], meas, (0, 1), np.stack([var, var], 1))
    _axis_update(state, cov, idx, meas, var)
    np.testing.assert_allclose(state[idx], ref_s, atol=1e-10)
    np.testing.assert_allclose(cov[idx], ref_c, atol=1e-10)


# -- independent reference filter ------------------------------------------------------------
# A few lines of plain numpy written from the module docstring (not from the project's algebra):
# the tracker's compiled predict / update (`_ctra_predict_inplace`, `_axis_predict`,
# `_update_tracks`) must give the same posterior, frame after frame.

def _wrap_ref(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _ctra_f(s, dt):
    """CTRA midpoint integration of [x, y, θ, v, ω, a]."""
    x, y, th, v, om, a = s
    d = v * dt + a * dt * dt / 2
    return np.array([x + d * np.cos(th + om * dt / 2), y + d * np.sin(th + om * dt / 2),
                     th + om * dt, v + a * dt, om, a])


def _fd_jacobian(f, s, eps=1e-6):
    return np.stack([(f(s + eps * e) - f(s - eps * e)) / (2 * eps) for e in np.eye(len(s))], 1)


def _ctra_q(dt, q, q_yaw):
    """White jerk q on (v, a), white yaw acceleration q_yaw on (θ, ω), jerk through the heading
    on the position (q dt⁵/20 per axis)."""
    chain = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    out = np.zeros((6, 6))
    out[np.ix_([3, 5], [3, 5])] = q * chain
    out[np.ix_([2, 4], [2, 4])] = q_yaw * chain
    out[0, 0] = out[1, 1] = q * dt**5 / 20
    return out


def _linear_fq(dt, q, model):
    """F and Q of CA (white jerk) / CV (white acceleration, acceleration pinned to 0)."""
    f = np.eye(6)
    f[0, 2] = f[1, 3] = dt
    out = np.zeros((6, 6))
    if model is MotionModel.CA:
        f[0, 4] = f[1, 5] = dt * dt / 2
        f[2, 4] = f[3, 5] = dt
        blk = q * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                            [dt**3 / 6, dt**2 / 2, dt]])
        for ax in (0, 1):
            out[np.ix_([ax, ax + 2, ax + 4], [ax, ax + 2, ax + 4])] = blk
    else:
        f[4, 4] = f[5, 5] = 0.0
        blk = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        for ax in (0, 1):
            out[np.ix_([ax, ax + 2], [ax, ax + 2])] = blk
    return f, out


def _kf_update(s, p, z, h, r, angle=None):
    """Textbook update; ``angle`` is the measurement row whose innovation is wrapped."""
    y = z - h @ s
    if angle is not None:
        y[angle] = _wrap_ref(y[angle])
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    return s + k @ y, (np.eye(len(s)) - k @ h) @ p


def _within_90(yaw, course):
    d = _wrap_ref(yaw - course)
    return course + (d - np.pi if d > np.pi / 2 else d + np.pi if d < -np.pi / 2 else d)


def _turning_detections(frames, dt):
    """One vehicle on an arc (speeding up, turning left), one 180°-flipped heading at frame 4."""
    t = np.arange(frames) * dt
    th = 0.3 + 0.25 * t
    v = 6.0 + 1.5 * t
    x = 12.0 + np.cumsum(v * np.cos(th)) * dt
    y = -3.0 + np.cumsum(v * np.sin(th)) * dt
    rng = np.random.default_rng(4)
    boxes = np.column_stack([x + rng.normal(0, 0.1, frames), y + rng.normal(0, 0.1, frames),
                             np.full(frames, 0.8), np.full(frames, 4.5), np.full(frames, 1.9),
                             np.full(frames, 1.6), th + rng.normal(0, 0.02, frames)])
    boxes[4, 6] = _wrap_ref(boxes[4, 6] + np.pi)
    return boxes


@pytest.mark.parametrize("model", [MotionModel.CTRA, MotionModel.CA, MotionModel.CV],
                         ids=["ctra (shipped)", "ca", "cv"])
def test_tracker_filter_equals_an_independent_reference(model):
    dt = 0.1
    params = ClassParams(q=0.7, q_yaw=0.2, r_pos=0.4, r_yaw=0.25, p0_vel=3.0, p0_acc=1.5,
                         p0_omega=0.6, giou_min=-0.9, max_dist=10.0)
    tracker = KalmanTracker(_cfg(motion_model=model, vehicle=params,
                                 lifecycle=LifecycleConfig(min_hits=1, max_age=3)))
    boxes = _turning_detections(12, dt)
    r2 = params.r_pos**2
    if model is MotionModel.CTRA:
        s = np.array([*boxes[0, :2], boxes[0, 6], 0.0, 0.0, 0.0])
        p = np.diag([r2, r2, params.r_yaw**2, params.p0_vel**2, params.p0_omega**2,
                     params.p0_acc**2])
        h = np.eye(6)[:3]
        r = np.diag([r2, r2, params.r_yaw**2])
    else:
        s = np.array([*boxes[0, :2], 0.0, 0.0, 0.0, 0.0])
        p0_acc2 = params.p0_acc**2 if model is MotionModel.CA else 0.0
        p = np.diag([r2, r2, params.p0_vel**2, params.p0_vel**2, p0_acc2, p0_acc2])
        h = np.eye(6)[:2]
        r = np.diag([r2, r2])
    for k, box in enumerate(boxes):
        out = tracker.step(_frame([box], [1], 1_000_000 + k * 100_000))
        if k:
            if model is MotionModel.CTRA:
                jac = _fd_jacobian(lambda v: _ctra_f(v, dt), s)
                s = _ctra_f(s, dt)
                p = jac @ p @ jac.T + _ctra_q(dt, params.q, params.q_yaw)
                z = np.array([box[0], box[1], _within_90(box[6], s[2])])
                s, p = _kf_update(s, p, z, h, r, angle=2)
                s[2] = _wrap_ref(s[2])
            else:
                f, q = _linear_fq(dt, params.q, model)
                s, p = f @ s, f @ p @ f.T + q
                s, p = _kf_update(s, p, box[:2], h, r)
        assert len(out) == 1 and len(tracker.state) == 1, k
        np.testing.assert_allclose(tracker.state[0], s, rtol=1e-7, atol=1e-8, err_msg=f"frame {k}")
        np.testing.assert_allclose(tracker.cov[0], p, rtol=1e-6, atol=1e-9, err_msg=f"frame {k}")
    assert np.linalg.norm(tracker.state[0, :2] - boxes[-1, :2]) < 0.5  # it does track the car


def test_ctra_jacobian_equals_finite_differences():
    from sttrack.tracking.kalman import _ctra_predict_inplace

    rng = np.random.default_rng(8)
    dt = 0.1
    for _ in range(20):
        s = np.r_[rng.normal(0, 10, 2), rng.uniform(-3, 3), rng.normal(5, 5), rng.normal(0, 0.5),
                  rng.normal(0, 2)]
        for col in range(6):  # a unit covariance column by column reads J P Jᵀ's columns
            p = np.zeros((1, 6, 6))
            p[0, col, col] = 1.0
            state = s[None].copy()
            _ctra_predict_inplace(state, p, dt, np.zeros(1), np.zeros(1))
            jac = _fd_jacobian(lambda v: _ctra_f(v, dt), s)
            np.testing.assert_allclose(p[0], np.outer(jac[:, col], jac[:, col]), atol=1e-7)
        np.testing.assert_allclose(state[0, [0, 1, 3, 4, 5]], _ctra_f(s, dt)[[0, 1, 3, 4, 5]],
                                   atol=1e-12)
        np.testing.assert_allclose(np.cos(state[0, 2]), np.cos(_ctra_f(s, dt)[2]), atol=1e-12)


@pytest.mark.parametrize("model", [MotionModel.CA, MotionModel.CV, MotionModel.CTRA],
                         ids=["ca", "cv", "ctra"])
def test_box_heading_turns_to_the_direction_of_travel(model):
    """A detector that reports every box heading backwards (180° off): once the track moves
    faster than ``align_speed`` its box heading is turned to the side of its velocity. The car
    drives towards -x (course ~3.04 rad), so a velocity read from the wrong components (vx = vy:
    a course of 45°, 2 m/s) neither passes the speed test nor points the right way."""
    frames = 30
    truth = trajectory(frames, 40.0, 3.0, -10.0, 1.0)
    seg = segment_from_world(truth[:, None], np.array([1], np.int8), ego_speed=0.0)
    det = seg.detections
    backwards = det.boxes.copy()
    backwards[:, 6] = _wrap_ref(backwards[:, 6] + np.pi)
    seg = dataclasses.replace(seg, detections=dataclasses.replace(det, boxes=backwards))
    tracks, _ = track_segment(KalmanTracker(_cfg(motion_model=model)), seg)
    assert len(set(tracks.object_ids)) == 1
    course = np.arctan2(1.0, -10.0)
    off = _wrap_ref(tracks.boxes[-10:, 6] - course)  # the last frames
    assert np.abs(off).max() < 0.05
