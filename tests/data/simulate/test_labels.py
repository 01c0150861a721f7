"""The label model (issue 11 item 5): annotated boxes, and motion derived from them offline."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.simulate import SimConfig, scene_seed, simulate_segment
from sttrack.data.simulate.config import LabelModel
from sttrack.data.simulate.labels import label_objects, local_quadratic_motion, smooth_noise, window_frames
from sttrack.errors import InputError
from sttrack.geometry.transforms import make_pose, pose_yaw, wrap_angle

EXACT = LabelModel(center_sigma_m=0.0, heading_sigma_rad=0.0, size_sigma_frac=0.0)
"""No annotation error: the labelled boxes are the true boxes (the motion is still derived)."""
DT = 0.1


def _reference_fit(tau: np.ndarray, x: np.ndarray, half: int) -> np.ndarray:
    """An independent weighted polynomial fit (numpy.polyfit): coefficients, highest first."""
    w = (1.0 - (np.abs(tau / DT) / (half + 1.0)) ** 3) ** 3
    deg = min(2, len(tau) - 1)
    if deg == 0:
        return np.zeros(3)
    coef = np.polyfit(tau, x, deg, w=np.sqrt(w))  # polyfit weights multiply the residuals
    return np.concatenate([np.zeros(2 - deg), coef])


def _reference_motion(frames: np.ndarray, xy: np.ndarray, f: int, half_v: int,
                      half_a: int) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration at frame ``f`` of a track labelled at ``frames`` (sorted)."""
    out = []
    for half, pick in ((half_v, 1), (half_a, 0)):
        m = np.abs(frames - f) <= half
        tau = (frames[m] - f) * DT
        coef = np.stack([_reference_fit(tau, xy[m, d] - xy[frames == f, d][0], half)
                         for d in range(2)])
        out.append(coef[:, pick] * (1.0 if pick == 1 else 2.0))
    return out[0], out[1]


# --- the fit -----------------------------------------------------------------------------------


MASKS = {
    "whole track": np.ones(30, bool),
    "track ends inside the segment": np.r_[np.zeros(4, bool), np.ones(20, bool), np.zeros(6, bool)],
    "gaps": np.r_[np.ones(5, bool), np.zeros(2, bool), [True], [False], np.ones(12, bool),
                  np.zeros(5, bool), np.ones(4, bool)],
    "short track of 3 frames": np.r_[np.zeros(13, bool), np.ones(3, bool), np.zeros(14, bool)],
}


@pytest.mark.parametrize("mask", list(MASKS.values()), ids=list(MASKS))
def test_fit_is_exact_for_quadratic_motion(mask):
    t = np.arange(30) * DT
    c0, b, c = np.array([[1e3, -2e3]]), np.array([[3.0, -1.5]]), np.array([[0.7, 0.2]])
    xy = (c0 + b * t[:, None] + c * t[:, None] ** 2)[:, None, :]
    v, a = local_quadratic_motion(xy, mask[:, None], DT, 3, 6)
    np.testing.assert_allclose(v[mask, 0], (b + 2 * c * t[:, None])[mask], atol=1e-8)
    np.testing.assert_allclose(a[mask, 0], np.broadcast_to(2 * c, (mask.sum(), 2)), atol=1e-6)
    assert not v[~mask].any() and not a[~mask].any()


def test_two_frames_are_linear_and_one_frame_is_still():
    xy = np.zeros((10, 2, 2))
    xy[3, 0], xy[4, 0] = (0.0, 0.0), (0.5, -0.2)  # two frames: a line through both
    xy[7, 1] = (4.0, 4.0)  # one frame: no derivative
    valid = np.zeros((10, 2), bool)
    valid[[3, 4], 0] = True
    valid[7, 1] = True
    v, a = local_quadratic_motion(xy, valid, DT, 5, 10)
    np.testing.assert_allclose(v[[3, 4], 0], [[5.0, -2.0], [5.0, -2.0]])
    assert not a.any() and not v[:, 1].any()


def test_fit_ignores_frames_without_labels():
    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.normal(size=(40, 3, 2)), axis=0)
    valid = rng.uniform(size=(40, 3)) < 0.7
    v, a = local_quadratic_motion(xy, valid, DT, 4, 9)
    garbage = np.where(valid[..., None], xy, 1e6)
    v2, a2 = local_quadratic_motion(garbage, valid, DT, 4, 9)
    np.testing.assert_array_equal(v, v2)
    np.testing.assert_array_equal(a, a2)


def test_fit_matches_an_independent_weighted_polyfit():
    rng = np.random.default_rng(5)
    xy = np.cumsum(np.cumsum(rng.normal(size=(50, 4, 2)), axis=0), axis=0) * 0.01
    valid = rng.uniform(size=(50, 4)) < 0.8
    valid[:, 3] = False
    valid[20:22, 3] = True  # a two-frame track
    v, a = local_quadratic_motion(xy, valid, DT, 5, 10)
    for n in range(4):
        frames = np.flatnonzero(valid[:, n])
        for f in frames:
            rv, ra = _reference_motion(frames, xy[frames, n], f, 5, 10)
            np.testing.assert_allclose(v[f, n], rv, atol=1e-9, err_msg=f"v object {n} frame {f}")
            np.testing.assert_allclose(a[f, n], ra, atol=1e-7, err_msg=f"a object {n} frame {f}")


def test_window_frames():
    assert window_frames(0.5, 0.1) == 5
    assert window_frames(0.01, 0.1) == 1  # at least one frame each side


# --- the annotation error ------------------------------------------------------------------------


def test_smooth_noise_is_stationary_unit_variance_and_smooth():
    x = smooth_noise(np.random.default_rng(0), (200, 20000), 10.0)
    for part in (x[:5], x[98:102], x[-5:]):  # no edge effect
        assert np.var(part) == pytest.approx(1.0, abs=0.05)
    # Gaussian kernel of std s: autocorrelation exp(-k^2 / (4 s^2)), derivative std 1 / (sqrt(2) s)
    lag1 = np.mean(x[1:] * x[:-1]) / np.mean(x * x)
    assert lag1 == pytest.approx(np.exp(-1 / 400), abs=1e-3)
    assert np.std(np.diff(x, axis=0)) == pytest.approx(np.sqrt(2 * (1 - np.exp(-1 / 400))), rel=0.05)


@pytest.fixture(scope="module")
def pair():
    """The same scene labelled with the default model and without annotation error."""
    cfg = SimConfig.for_profile("strong", frames=80)
    seed = scene_seed(7, 1)
    return (simulate_segment("t1", seed, cfg),
            simulate_segment("t1", seed, cfg.replace(labels=EXACT)))


def _common(a, b):
    """Row indices of the label rows present in both segments' labels, matched by (id, time)."""
    ka = np.char.add(a.labels.object_ids.astype(str), a.labels.timestamps_micros.astype(str))
    kb = np.char.add(b.labels.object_ids.astype(str), b.labels.timestamps_micros.astype(str))
    _, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    return ia, ib


def test_other_streams_are_unchanged(pair):
    labelled, exact = pair
    wide = simulate_segment("t1", scene_seed(7, 1), SimConfig.for_profile("strong", frames=80).replace(
        labels=LabelModel(center_sigma_m=0.1, speed_window_s=1.0, accel_window_s=2.0)))
    for other in (exact, wide):
        np.testing.assert_array_equal(labelled.world_from_vehicle, other.world_from_vehicle)
        d0, d1 = labelled.detections, other.detections
        for f in dataclasses.fields(d0):
            if f.name != "extra":
                np.testing.assert_array_equal(getattr(d0, f.name), getattr(d1, f.name), err_msg=f.name)
        for k in d0.extra:
            np.testing.assert_array_equal(d0.extra[k], d1.extra[k], err_msg=k)
        ia, ib = _common(labelled, other)
        assert len(ia) > 0.99 * len(labelled.labels)
        for k in ("sim_true_speed_x", "sim_true_speed_y", "sim_true_accel_x", "sim_true_accel_y",
                  "sim_visibility"):
            np.testing.assert_array_equal(labelled.labels.extra[k][ia], other.labels.extra[k][ib])
        np.testing.assert_array_equal(labelled.labels.num_lidar_points[ia],
                                      other.labels.num_lidar_points[ib])
    assert not np.array_equal(labelled.labels.boxes[ia], wide.labels.boxes[ib])  # settings act


def test_same_seed_same_labels():
    cfg = SimConfig.for_profile("strong", frames=30)
    a, b = (simulate_segment("d", scene_seed(7, 2), cfg) for _ in range(2))
    for f in ("boxes", "speed", "accel", "timestamps_micros"):
        np.testing.assert_array_equal(getattr(a.labels, f), getattr(b.labels, f))


def test_annotation_error_is_small_smooth_and_per_track_in_size(pair):
    labelled, exact = pair
    ia, ib = _common(labelled, exact)
    la, lb = labelled.labels, exact.labels
    err = la.boxes[ia] - lb.boxes[ib]
    # centre error: sigma 0.03 m per world axis (a rotation of the vehicle frame keeps it)
    assert np.std(err[:, :2]) == pytest.approx(0.03, rel=0.25)
    assert np.std(wrap_angle(err[:, 6])) == pytest.approx(0.01, rel=0.25)
    # size: one relative error per track and dimension; the box bottom stays on the ground
    ratio = la.boxes[ia, 3:6] / lb.boxes[ib, 3:6]
    ids = la.object_ids[ia].astype(str)
    for oid in np.unique(ids)[:20]:
        np.testing.assert_allclose(ratio[ids == oid], ratio[ids == oid][:1].repeat((ids == oid).sum(), 0))
    assert np.std(ratio) == pytest.approx(0.01, rel=0.3)
    np.testing.assert_allclose(la.boxes[ia, 2] - la.boxes[ia, 5] / 2, lb.boxes[ib, 2] - lb.boxes[ib, 5] / 2,
                               atol=1e-12)
    # smooth in time: consecutive frames of one object have nearly the same world-frame error
    frame = np.searchsorted(labelled.timestamps_micros, la.timestamps_micros[ia])
    pose = labelled.world_from_vehicle[frame]
    e_world = np.einsum("nij,nj->ni", pose[:, :2, :2], err[:, :2])
    o = np.lexsort((frame, ids))
    nxt = (ids[o][1:] == ids[o][:-1]) & (frame[o][1:] == frame[o][:-1] + 1)
    e0, e1 = e_world[o[:-1][nxt]], e_world[o[1:][nxt]]
    assert np.corrcoef(e0.ravel(), e1.ravel())[0, 1] > 0.99


def test_labelled_motion_is_the_smoothed_derivative_of_the_labelled_boxes(pair):
    seg = pair[0]
    lab = seg.labels
    frame = np.searchsorted(seg.timestamps_micros, lab.timestamps_micros)
    pose = seg.world_from_vehicle[frame]
    xy = np.einsum("nij,nj->ni", pose[:, :2, :2], lab.boxes[:, :2]) + pose[:, :2, 3]
    yaw = pose_yaw(pose)
    c, s = np.cos(yaw), np.sin(yaw)
    v = np.stack([c * lab.speed[:, 0] - s * lab.speed[:, 1], s * lab.speed[:, 0] + c * lab.speed[:, 1]], 1)
    a = np.stack([c * lab.accel[:, 0] - s * lab.accel[:, 1], s * lab.accel[:, 0] + c * lab.accel[:, 1]], 1)
    ids = lab.object_ids.astype(str)
    model = LabelModel()
    hv, ha = window_frames(model.speed_window_s, DT), window_frames(model.accel_window_s, DT)
    checked = ends = 0
    for oid in np.unique(ids):
        rows = np.flatnonzero(ids == oid)
        rows = rows[np.argsort(frame[rows])]
        frames = frame[rows]
        for k in range(0, len(rows), 5):
            rv, ra = _reference_motion(frames, xy[rows], frames[k], hv, ha)
            np.testing.assert_allclose(v[rows[k]], rv, atol=1e-8, err_msg=f"{oid} frame {frames[k]}")
            np.testing.assert_allclose(a[rows[k]], ra, atol=1e-6, err_msg=f"{oid} frame {frames[k]}")
            checked += 1
            ends += k < hv
    assert checked > 300 and ends > 20


# --- accuracy of the labels against the truth, on a world with known motion ----------------------


def _synthetic_world(frames: int = 120):
    """True boxes of known motions seen from an ego driving a circle (vehicle frame)."""
    t = np.arange(frames) * DT
    ego_yaw = 0.2 * t  # the ego turns: 8 m/s on r = 40 m
    ego_xy = 40.0 * np.stack([np.sin(ego_yaw), 1.0 - np.cos(ego_yaw)], 1)
    poses = np.stack([make_pose(x, y, h) for (x, y), h in zip(ego_xy, ego_yaw, strict=True)])
    tracks = []
    for r, v, cx, cy in ((12.0, 6.0, 10.0, 30.0), (25.0, 9.0, -20.0, -10.0)):  # turning cars
        th = v / r * t
        tracks.append((np.stack([cx + r * np.cos(th), cy + r * np.sin(th)], 1), th + np.pi / 2,
                       v * np.stack([-np.sin(th), np.cos(th)], 1),
                       -v * v / r * np.stack([np.cos(th), np.sin(th)], 1)))
    for x0, y0, h in ((15.0, 5.0, 0.3), (-5.0, 20.0, 2.0), (30.0, -8.0, -1.0)):  # parked
        tracks.append((np.tile([x0, y0], (frames, 1)), np.full(frames, h), np.zeros((frames, 2)),
                       np.zeros((frames, 2))))
    # a pedestrian that walks, stops for 3 s and walks again (ramps of 1 m/s^2)
    acc = np.where((t > 2.0) & (t <= 3.4), -1.0, np.where((t > 6.4) & (t <= 7.8), 1.0, 0.0))
    speed = 1.4 + np.cumsum(acc) * DT
    dist = np.cumsum(speed) * DT
    d = np.array([np.cos(0.7), np.sin(0.7)])
    tracks.append((np.array([5.0, -5.0]) + dist[:, None] * d, np.full(frames, 0.7),
                   speed[:, None] * d, acc[:, None] * d))
    n = len(tracks)
    boxes = np.zeros((frames, n, 7))
    v_true, a_true = np.zeros((frames, n, 2)), np.zeros((frames, n, 2))
    c, s = np.cos(ego_yaw)[:, None], np.sin(ego_yaw)[:, None]
    for i, (p, h, v, a) in enumerate(tracks):
        rel = p - ego_xy
        boxes[:, i, 0] = (c * rel[:, :1] + s * rel[:, 1:])[:, 0]
        boxes[:, i, 1] = (-s * rel[:, :1] + c * rel[:, 1:])[:, 0]
        boxes[:, i, 3:6] = (4.5, 1.9, 1.6) if i < n - 1 else (0.7, 0.7, 1.8)
        boxes[:, i, 2] = boxes[:, i, 5] / 2
        boxes[:, i, 6] = wrap_angle(h - ego_yaw)
        v_true[:, i] = np.concatenate([c * v[:, :1] + s * v[:, 1:], -s * v[:, :1] + c * v[:, 1:]], 1)
        a_true[:, i] = np.concatenate([c * a[:, :1] + s * a[:, 1:], -s * a[:, :1] + c * a[:, 1:]], 1)
    labelled = np.ones((frames, n), bool)
    labelled[:30, 1] = False  # the second car comes into view late and leaves early
    labelled[100:, 1] = False
    return boxes, labelled, poses, v_true, a_true


# The mean label errors of the default model on the synthetic world (seed 0), pinned to their
# deterministic values (re-pin only when the label model changes, naming why in the commit), and
# inside issue 11's bands: 0.005-0.05 m/s and 0.01-0.10 m/s^2.
PINNED = {
    "turning cars": (0.034832779038160684, 0.05449258910414688),
    "parked cars": (0.03266383660409739, 0.037284038217486305),
    "pedestrian stopping and starting": (0.029653468047882128, 0.07586390568282951),
}
GROUPS = {"turning cars": [0, 1], "parked cars": [2, 3, 4], "pedestrian stopping and starting": [5]}


@pytest.fixture(scope="module")
def synthetic_errors():
    boxes, labelled, poses, v_true, a_true = _synthetic_world()
    out = label_objects(np.random.default_rng(0), boxes, labelled, poses, DT, LabelModel(), 1e3)
    assert np.array_equal(out.kept, labelled)
    ev = np.linalg.norm(out.speed - v_true, axis=2)
    ea = np.linalg.norm(out.accel - a_true, axis=2)
    return {g: (float(ev[:, cols][labelled[:, cols]].mean()), float(ea[:, cols][labelled[:, cols]].mean()))
            for g, cols in GROUPS.items()}


@pytest.mark.parametrize("group", list(GROUPS))
def test_label_error_on_known_motion(synthetic_errors, group):
    ev, ea = synthetic_errors[group]
    assert (ev, ea) == pytest.approx(PINNED[group], rel=1e-9)
    assert 0.005 <= ev <= 0.05 and 0.01 <= ea <= 0.10


def test_without_annotation_error_only_the_smoothing_remains():
    boxes, labelled, poses, v_true, a_true = _synthetic_world()
    out = label_objects(np.random.default_rng(0), boxes, labelled, poses, DT, EXACT, 1e3)
    np.testing.assert_allclose(out.boxes, boxes, atol=1e-9)
    # parked: exactly 0
    assert np.abs(out.speed[:, 2:5]).max() < 1e-9 and np.abs(out.accel[:, 2:5]).max() < 1e-9
    # a circle (6 m/s, r = 12 m): only the local quadratic's bias, from the jerk j = v w^2 =
    # 1.5 m/s^3: about j h^2 / 6 on the speed (h = 0.3 s); on the acceleration small inside the
    # track, about j h (h = 0.5 s) where the fit is one-sided (the segment's ends)
    e_v = np.linalg.norm(out.speed[:, 0] - v_true[:, 0], axis=1)
    e_a = np.linalg.norm(out.accel[:, 0] - a_true[:, 0], axis=1)
    assert 0.005 < e_v.max() < 1.5 * 0.3**2 / 6
    assert e_a[5:-5].max() < 0.02 and 0.1 < e_a.max() < 1.5 * 0.5


# --- settings --------------------------------------------------------------------------------------


@pytest.mark.parametrize("labels, name", [
    pytest.param({"center_sigma_m": -0.01}, "labels.center_sigma_m", id="negative centre error"),
    pytest.param({"size_sigma_frac": 0.5}, "labels.size_sigma_frac", id="size error too large"),
    pytest.param({"error_corr_s": 0.0}, "labels.error_corr_s", id="zero correlation time"),
    pytest.param({"speed_window_s": -1.0}, "labels.speed_window_s", id="negative window"),
    pytest.param({"accel_window": 1.0}, "accel_window", id="unknown key"),
])
def test_bad_label_settings_are_one_line_errors(labels, name):
    with pytest.raises(InputError) as exc:
        SimConfig.from_dict({"labels": labels})
    assert name in str(exc.value) and "\n" not in str(exc.value)


def test_bad_label_settings_on_the_command_line(tmp_path, capsys):
    cfg = tmp_path / "world.toml"
    cfg.write_text("frames = 5\n[labels]\nheading_sigma_rad = -1.0\n")
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--out", str(tmp_path / "out"), "--scenes", "1", "--config", str(cfg),
              "--quiet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "labels.heading_sigma_rad" in err[0] and "world.toml" in err[0]
    assert not (tmp_path / "out").exists()
