import numpy as np
import pytest

from sttrack.model import features as F


def _records(n, rng):
    boxes = np.column_stack([rng.uniform(-50, 50, (n, 3)), rng.uniform(0.5, 5, (n, 3)),
                             rng.uniform(-np.pi, np.pi, n)])
    return F.world_records(boxes, rng.normal(size=(n, 2)), rng.normal(size=(n, 2)),
                           rng.integers(1, 5, n), rng.uniform(0, 1, n))


def test_translation_invariant():
    rng = np.random.default_rng(0)
    rec = _records(8, rng)
    app = rng.normal(size=(8, 3)).astype(np.float32)
    origin = np.array([3.0, -2.0, 0.5])
    a = F.detection_features(rec, app, np.zeros(8), origin, 0.3)
    shifted = rec.copy()
    shifted[:, :3] += [1000.0, -500.0, 2.0]
    b = F.detection_features(shifted, app, np.zeros(8), origin + [1000.0, -500.0, 2.0], 0.3)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_rotation_of_world_and_reference_frame_cancels():
    rng = np.random.default_rng(1)
    rec = _records(5, rng)
    app = np.zeros((5, 0), np.float32)
    origin = np.array([1.0, 2.0, 0.0])
    phi = 0.7
    c, s = np.cos(phi), np.sin(phi)
    r = np.array([[c, -s], [s, c]])
    rot = rec.copy()
    rot[:, :2] = rec[:, :2] @ r.T
    rot[:, 6] = rec[:, 6] + phi
    rot[:, 7:9] = rec[:, 7:9] @ r.T
    rot[:, 9:11] = rec[:, 9:11] @ r.T
    o2 = origin.copy()
    o2[:2] = origin[:2] @ r.T
    a = F.detection_features(rec, app, np.zeros(5), origin, 0.2)
    b = F.detection_features(rot, app, np.zeros(5), o2, 0.2 + phi)
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_layout_values():
    rec = F.world_records(np.array([[12.0, 5.0, 1.0, 4.0, 2.0, 1.5, np.pi / 2]]),
                          np.array([[0.0, 10.0]]), np.array([[np.nan, np.nan]]), [1], [0.8])
    f = F.detection_features(rec, np.array([[np.nan, np.nan]], np.float32), np.array([-0.2]),
                             np.array([10.0, 5.0, 0.0]), np.pi / 2)[0]
    # Reference x axis points along world +y: the detection 2 m along world +x is at y_ref = -2.
    np.testing.assert_allclose(f[0:3], [0.0, -0.2, 0.1], atol=1e-6)
    np.testing.assert_allclose(f[3:6], np.log([4.0, 2.0, 1.5]), atol=1e-6)
    np.testing.assert_allclose(f[6:8], [0.0, 1.0], atol=1e-6)  # heading along the ref x axis
    np.testing.assert_allclose(f[8:10], [1.0, 0.0], atol=1e-6)  # 10 m/s along ref x, scaled
    np.testing.assert_allclose(f[10:12], [0.0, 0.0])  # null accel -> 0
    assert f[F.COL_MOTION_FLAG] == 1.0
    assert f[F.COL_DT] == pytest.approx(-0.2)
    assert f[14] == pytest.approx(0.8)
    np.testing.assert_array_equal(f[15:20], [0, 1, 0, 0, 0])
    assert f[F.COL_APPEARANCE_FLAG] == 0.0 and not f[F.BASE_DIM:].any()


@pytest.mark.parametrize("drop_app,drop_mot", [(True, False), (False, True), (True, True)],
                         ids=["appearance", "motion", "both"])
def test_drop_optional(drop_app, drop_mot):
    rng = np.random.default_rng(2)
    rec = _records(6, rng).reshape(2, 3, -1)
    app = rng.normal(size=(2, 3, 4)).astype(np.float32)
    f = F.detection_features(rec, app, np.zeros((2, 3)), np.zeros((2, 1, 3)), np.zeros((2, 1)))
    out = F.drop_optional(f, np.array([drop_app, False]), np.array([drop_mot, False]))
    np.testing.assert_array_equal(out[1], f[1])
    assert (out[0, :, F.COL_APPEARANCE_FLAG:] == 0).all() == drop_app
    assert (out[0, :, F.COL_MOTION_FLAG] == 0).all() == drop_mot
    np.testing.assert_array_equal(out[0, :, :8], f[0, :, :8])


def test_states_round_trip():
    rng = np.random.default_rng(3)
    s = rng.normal(size=(7, 6)) * 10
    origin = rng.normal(size=(7, 3))
    yaw = rng.uniform(-3, 3, 7)
    ref = F.states_to_reference(s, origin, yaw)
    np.testing.assert_allclose(F.states_to_world(ref, origin, yaw), s, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(ref[:, 2:4], axis=1), np.linalg.norm(s[:, 2:4], axis=1))


def test_frame_free_columns_and_per_frame_completion():
    rng = np.random.default_rng(4)
    rec = _records(12, rng).reshape(3, 4, -1)
    rec[0, 1, 7:9] = np.nan  # no detector motion
    app = rng.normal(size=(3, 4, 5)).astype(np.float32)
    app[1, 2] = np.nan  # no appearance
    static = F.frame_free_features(rec, app)
    frames = [(rng.normal(size=(3, 4)), rng.normal(size=(3, 1, 3)) * 50, rng.uniform(-3, 3))
              for _ in range(2)]
    full = [F.detection_features(rec, app, *f) for f in frames]
    fixed = np.r_[3:6, 14:F.BASE_DIM + 5]
    for f, want in zip(frames, full, strict=True):
        np.testing.assert_array_equal(want[..., fixed], static[..., fixed])
        out = static.copy()
        out[..., np.setdiff1d(np.arange(F.BASE_DIM + 5), fixed)] = np.nan  # must all be written
        F.write_frame_features(out, rec, *f)
        np.testing.assert_array_equal(out, want)
    assert not np.array_equal(full[0], full[1])


# -- the track's own reference frame (yaw invariance by construction) ------------------------


def _rigid(rec, phi, shift):
    """World records moved by the rigid motion (rotation phi about z, then translation)."""
    c, s = np.cos(phi), np.sin(phi)
    r = np.array([[c, -s], [s, c]])
    out = rec.copy()
    out[..., 0:2] = rec[..., 0:2] @ r.T + shift[:2]
    out[..., 2] = rec[..., 2] + shift[2]
    out[..., 6] = np.mod(rec[..., 6] + phi + np.pi, 2 * np.pi) - np.pi
    out[..., 7:9] = rec[..., 7:9] @ r.T
    out[..., 9:11] = rec[..., 9:11] @ r.T
    return out, r


def _histories(rng, b=64, t=6):
    """(B, T) histories mixing every branch of the rule: detector course, displacement course
    (no detector velocity), none (static, no velocity), single detections, 180-degree flips."""
    rec = _records(b * t, rng).reshape(b, t, -1)
    velocity = rng.normal(size=(b, 2)) * rng.choice([0.1, 5.0], (b, 1))
    rec[..., 0:2] = rec[:, :1, 0:2] - velocity[:, None, :] * 0.1 * np.arange(t)[None, :, None]
    rec[..., 7:9] = velocity[:, None, :] + rng.normal(size=(b, t, 2)) * 0.1
    rec[::3, :, 7:11] = np.nan  # detections without velocity
    valid = np.arange(t)[None, :] < rng.integers(1, t + 1, b)[:, None]
    valid[::5] = np.arange(t) == 0  # tracks of one detection
    return rec, valid


@pytest.mark.parametrize(("phi", "shift"), [(0.0, [500.0, -300.0, 4.0]), (0.61, [0.0, 0.0, 0.0]),
                                            (-2.09, [37.0, 12.0, -1.0]), (np.pi, [1.0, 2.0, 0.0])],
                         ids=["translation", "rotation 35 deg", "rotation -120 deg and shift",
                              "rotation 180 deg"])
def test_features_and_states_are_equivariant_under_rigid_motions(phi, shift):
    rng = np.random.default_rng(5)
    rec, valid = _histories(rng)
    ctx = _records(64 * 4, rng).reshape(64, 4, -1)
    app = rng.normal(size=(64, 6, 3)).astype(np.float32)
    moved, r = _rigid(rec, phi, np.asarray(shift))
    moved_ctx, _ = _rigid(ctx, phi, np.asarray(shift))
    yaw = F.reference_yaw(rec, valid)
    yaw_moved = F.reference_yaw(moved, valid)
    # the frame turns with the world: its yaw gains phi (mod 2 pi), no more
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw_moved - yaw - phi))), 0.0, atol=1e-9)
    origin, origin_moved = rec[:, :1, :3], moved[:, :1, :3]
    for a, b in ((rec, moved), (ctx, moved_ctx)):
        dt = rng.normal(size=a.shape[:2])
        want = F.detection_features(a, app[:, : a.shape[1]], dt, origin, yaw[:, None])
        got = F.detection_features(b, app[:, : b.shape[1]], dt, origin_moved, yaw_moved[:, None])
        np.testing.assert_allclose(got, want, atol=1e-5)
    # a state the model outputs in the frame maps to the moved world state
    state_ref = rng.normal(size=(64, 6))
    world = F.states_to_world(state_ref, origin[:, 0], yaw)
    world_moved = F.states_to_world(state_ref, origin_moved[:, 0], yaw_moved)
    np.testing.assert_allclose(world_moved[:, 0:2], world[:, 0:2] @ r.T + np.asarray(shift)[:2],
                               atol=1e-8)
    np.testing.assert_allclose(world_moved[:, 2:4], world[:, 2:4] @ r.T, atol=1e-9)
    np.testing.assert_allclose(world_moved[:, 4:6], world[:, 4:6] @ r.T, atol=1e-9)


def _one(heading, speed=(np.nan, np.nan), positions=((0.0, 0.0),)):
    """A history of detections at ``positions`` (most recent first) with ``heading``."""
    t = len(positions)
    boxes = np.zeros((t, 7))
    boxes[:, 0:2] = positions
    boxes[:, 3:6] = (4.0, 2.0, 1.5)
    boxes[:, 6] = heading
    rec = F.world_records(boxes, np.tile(speed, (t, 1)), np.full((t, 2), np.nan), np.ones(t),
                          np.ones(t))
    return rec[None], np.ones((1, t), bool)


@pytest.mark.parametrize(
    ("heading", "speed", "positions", "want"),
    [(0.4, (np.nan, np.nan), ((0.0, 0.0),), 0.4),
     (0.4 - np.pi, (np.cos(0.4) * 8, np.sin(0.4) * 8), ((0.0, 0.0),), 0.4),
     (0.4, (np.cos(0.4) * 8, np.sin(0.4) * 8), ((0.0, 0.0),), 0.4),
     (0.4 - np.pi, (0.05, 0.1), ((0.0, 0.0),), 0.4 - np.pi),
     (2.0, (np.nan, np.nan), ((np.cos(2.0 + np.pi) * 3, np.sin(2.0 + np.pi) * 3), (0.0, 0.0)),
      2.0 - np.pi),
     (2.0, (np.nan, np.nan), ((0.3, 0.2), (0.0, 0.0)), 2.0),
     (2.0, (np.cos(2.0) * 3, np.sin(2.0) * 3),
      ((np.cos(2.0 + np.pi) * 3, np.sin(2.0 + np.pi) * 3), (0.0, 0.0)), 2.0),
     (0.0, (0.0, 3.0), ((0.0, 0.0),), 0.0),
     (0.0, (np.nan, np.nan), ((0.0, -2.0), (0.0, 0.0)), 0.0)],
    ids=["one detection, no velocity: its heading", "flipped heading, moving: turned back",
         "heading along the velocity", "static (0.11 m/s): the heading as measured",
         "no velocity: the displacement gives the course", "no velocity, moved < 1 m: heading",
         "the detector's velocity wins over the displacement",
         "velocity exactly across the heading: not against it", "displacement exactly across"])
def test_reference_yaw_rule(heading, speed, positions, want):
    rec, valid = _one(heading, speed, positions)
    got = F.reference_yaw(rec, valid)[0]
    assert np.angle(np.exp(1j * (got - want))) == pytest.approx(0.0, abs=1e-12)
    assert -np.pi <= got < np.pi
    assert F._reference_yaw_one(rec[0], valid[0]) == got  # the compiled per-track rule


def test_batched_leading_dimensions_equal_the_flat_call():
    """Documented (...) shapes: two leading dimensions give the flat call's values."""
    rng = np.random.default_rng(8)
    rec = _records(2 * 3 * 4, rng).reshape(2, 3, 4, -1)
    rec[0, :, :, 7:9] = np.nan  # no detector velocity: the displacement from the oldest slot
    valid = rng.uniform(size=(2, 3, 4)) < 0.7
    valid[..., 0] = True
    yaw = F.reference_yaw(rec, valid)
    assert yaw.shape == (2, 3)
    np.testing.assert_array_equal(yaw.reshape(-1), F.reference_yaw(rec.reshape(6, 4, -1),
                                                                   valid.reshape(6, 4)))
    states = rng.normal(size=(2, 3, 6)) * 5
    origin = rng.normal(size=(2, 3, 3))
    ref = F.states_to_reference(states, origin, yaw)
    assert ref.shape == (2, 3, 6)
    np.testing.assert_array_equal(ref.reshape(6, 6), F.states_to_reference(
        states.reshape(6, 6), origin.reshape(6, 3), yaw.reshape(6)))
    np.testing.assert_allclose(F.states_to_world(ref, origin, yaw), states, atol=1e-9)


def test_reference_yaw_ignores_padding():
    rec, valid = _one(1.0, (np.nan, np.nan), ((0.0, 0.0), (0.2, 0.0)))
    padded = np.concatenate([rec, np.zeros_like(rec)], axis=1)
    padded[0, 2:, 0:2] = [[-50.0, 40.0], [30.0, 30.0]]  # far away, but padding
    mask = np.array([[True, True, False, False]])
    assert F.reference_yaw(padded, mask)[0] == pytest.approx(F.reference_yaw(rec, valid)[0])
