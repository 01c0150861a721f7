"""Unit tests of the simulator's parts: path geometry, traffic and pedestrian dynamics, signals,
visibility, and the detector's random processes."""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
import pytest

from sttrack.data.simulate import DetectorProfile, SimConfig, agents, sensor, world
from sttrack.data.simulate.detector import ar1, episodes
from sttrack.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


# --- path geometry: velocity and acceleration are the exact derivatives ---------------------

PATHS = {
    # p0x, p0y, h0, len0, kappa, len1, d0, dd, s_c, len_c
    "straight": (1.0, 2.0, 0.3, world.FAR, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    "lane change": (0.0, 0.0, -1.0, world.FAR, 0.0, 0.0, -1.0, 3.5, 5.0, 40.0),
    "right turn arc": (0.0, 0.0, 0.0, 10.0, -1 / 6.0, 6.0 * math.pi / 2, 0.0, 0.0, 0.0, 1.0),
    "left turn exit": (0.0, 0.0, math.pi / 2, 10.0, 1 / 12.0, 12.0 * math.pi / 2, 0.0, 0.0, 0.0, 1.0),
}


@pytest.mark.parametrize(("path", "s0"), [
    pytest.param("straight", 3.0, id="straight"),
    pytest.param("lane change", 20.0, id="during a lane change"),
    pytest.param("right turn arc", 12.0, id="on a right-turn arc"),
    pytest.param("left turn exit", 40.0, id="after a left turn"),
])
def test_pose_derivatives_are_exact(path, s0):
    params = PATHS[path]
    v0, a0, h = 4.0, 0.7, 1e-4

    def at(t):
        s = s0 + v0 * t + 0.5 * a0 * t * t
        return np.array(agents._pose(*params, s, v0 + a0 * t, a0))

    mid, before, after = at(0.0), at(-h), at(h)
    np.testing.assert_allclose((after[:2] - before[:2]) / (2 * h), mid[3:5], atol=1e-5)
    np.testing.assert_allclose((after[3:5] - before[3:5]) / (2 * h), mid[5:7], atol=1e-4)
    # the heading is the direction of motion
    assert math.isclose(math.atan2(mid[4], mid[3]), mid[2], abs_tol=1e-9)


def test_turn_arc_joins_the_pieces_continuously():
    params = PATHS["right turn arc"]
    end0 = params[3]
    end1 = end0 + params[5]
    for s in (end0, end1):
        a = np.array(agents._pose(*params, s - 1e-7, 1.0, 0.0))
        b = np.array(agents._pose(*params, s + 1e-7, 1.0, 0.0))
        np.testing.assert_allclose(a[:5], b[:5], atol=1e-5)
    exit_heading = agents._pose(*params, end1 + 5.0, 1.0, 0.0)[2]
    assert math.isclose(exit_heading, -math.pi / 2, abs_tol=1e-9)


# --- traffic ----------------------------------------------------------------------------------

def _paths(n, u0, v_init, v_des, s_stop=None, length=4.5):
    z = np.zeros(n)
    return world.VehiclePaths(
        p0=np.stack([np.asarray(u0, float), z], 1), h0=z.copy(), len0=np.full(n, world.FAR),
        kappa=z.copy(), len1=z.copy(), d0=z.copy(), dd=z.copy(), s_c=z.copy(), len_c=np.ones(n),
        s_init=z.copy(), v_init=np.asarray(v_init, float) * np.ones(n),
        v_des=np.asarray(v_des, float) * np.ones(n), v_turn=np.full(n, 1e9), a_max=np.full(n, 1.5),
        b_comf=np.full(n, 2.0), headway_s=np.full(n, 1.5), gap_min_m=np.full(n, 2.0),
        s_stop=np.full(n, -world.FAR) if s_stop is None else np.asarray(s_stop, float),
        road=np.zeros(n, np.int64), approach=np.zeros(n, np.int64), go_step=np.zeros(n, np.int64),
        length=np.full(n, length), width=np.full(n, 1.9), height=np.full(n, 1.5),
        kind=np.zeros(n, np.int64))


def _run(paths, steps, signal=None):
    sig = np.zeros((steps, 2), np.int8) if signal is None else signal
    return agents.simulate_vehicles(paths, sig, np.zeros((steps, 0, 2)), 0.1)


def test_free_vehicle_reaches_desired_speed_smoothly():
    out = _run(_paths(1, [0.0], 0.0, 12.0), 400)
    speed = np.hypot(out[:, 0, 3], out[:, 0, 4])
    accel = out[:, 0, 5]
    assert speed[-1] == pytest.approx(12.0, abs=0.3)
    assert np.all(np.diff(speed) >= -1e-9)
    assert np.abs(np.diff(accel)).max() <= 2.5 * 0.1 + 1e-9  # jerk-limited pulling away


def test_vehicle_stops_at_red_and_goes_at_green():
    steps = 400
    signal = np.full((steps, 2), 2, np.int8)
    signal[250:] = 0
    out = _run(_paths(1, [0.0], 10.0, 12.0, s_stop=[80.0]), steps, signal)
    front = out[:, 0, 0] + 2.25
    speed = np.hypot(out[:, 0, 3], out[:, 0, 4])
    assert front[:250].max() <= 80.0 + 0.5
    assert speed[240] < 0.05
    assert speed[-1] > 5.0 and front[-1] > 100.0


def test_follower_keeps_its_distance():
    # a slow leader 30 m ahead; the follower wants 15 m/s
    out = _run(_paths(2, [30.0, 0.0], [5.0, 12.0], [5.0, 15.0]), 600)
    gap = out[:, 0, 0] - out[:, 1, 0] - 4.5
    assert gap.min() > 2.0
    assert np.hypot(out[-1, 1, 3], out[-1, 1, 4]) == pytest.approx(5.0, abs=0.2)


def test_pedestrian_on_the_road_stops_traffic():
    steps = 200
    ped = np.zeros((steps, 1, 2))
    ped[:, 0] = [60.0, 0.0]
    out = agents.simulate_vehicles(_paths(1, [0.0], 10.0, 12.0), np.zeros((steps, 2), np.int8),
                                   ped, 0.1)
    assert out[:, 0, 0].max() + 2.25 < 60.0 - 0.3
    assert np.hypot(out[-1, 0, 3], out[-1, 0, 4]) < 0.1


# --- pedestrians --------------------------------------------------------------------------------

def _walker(waypoints, dwell, wait_road=None):
    k = len(waypoints)
    wp = np.zeros((1, 4, 2))
    wp[0, :k] = waypoints
    dw = np.zeros((1, 4))
    dw[0, :k] = dwell
    wr = np.full((1, 4), -1, np.int64)
    if wait_road is not None:
        wr[0, :k] = wait_road
    return world.Walkers(waypoints=wp, num_waypoints=np.array([k]), dwell_s=dw, wait_road=wr,
                         v_des=np.array([1.4]), heading0=np.array([0.0]), length=np.ones(1),
                         width=np.ones(1), height=np.ones(1))


def test_walker_stops_at_waypoints():
    w = _walker([[0, 0], [10, 0], [10, 10]], [0.0, 3.0, 0.0])
    out = agents.simulate_walkers(w, np.zeros((400, 2)), 0.1)
    np.testing.assert_allclose(out[-1, 0, :2], [10, 10], atol=0.06)
    speed = np.hypot(out[:, 0, 3], out[:, 0, 4])
    at_corner = np.linalg.norm(out[:, 0, :2] - [10, 0], axis=1) < 0.06
    assert at_corner.sum() >= 25  # the 3 s dwell
    assert speed.max() <= 1.4 + 1e-9
    assert out[0, 0, 2] == pytest.approx(0.0) and out[-1, 0, 2] == pytest.approx(math.pi / 2)


def test_walker_waits_for_the_walk_signal():
    # crossing road 1 needs road 0 green with enough time left
    w = _walker([[0, 0], [0, 12]], [0.0, 0.0], wait_road=[1, -1])
    green_left = np.zeros((300, 2))
    green_left[150:, 0] = 20.0
    out = agents.simulate_walkers(w, green_left, 0.1)
    assert np.abs(out[:150, 0, :2]).max() == 0.0
    assert out[-1, 0, 1] == pytest.approx(12.0, abs=0.06)


# --- signals -------------------------------------------------------------------------------------

def test_signals_never_both_green():
    roads = world.build_road_map(np.random.default_rng(3), SimConfig(), 30.0)
    state, left = roads.signal_states(2000, 0.1)
    assert not np.any((state[:, 0] == 0) & (state[:, 1] == 0))
    assert set(np.unique(state)) == {0, 1, 2}
    assert np.all((left > 0) == (state == 0))
    assert left.max() <= roads.green_s.max() + 1e-9


# --- visibility and points -------------------------------------------------------------------

def _boxes(rows):
    return np.asarray(rows, float)[None]  # (1, A, 7)


@pytest.mark.parametrize(("rows", "expect"), [
    pytest.param([[20, 0, 0.8, 4.5, 1.9, 1.6, 0]], [1.0], id="alone"),
    pytest.param([[10, 0, 1.6, 12, 2.5, 3.2, 0], [30, 0, 0.8, 4.5, 1.9, 1.6, 0]], [1.0, 0.0],
                 id="car behind a bus"),
    pytest.param([[40, 0, 0.8, 4.5, 1.9, 1.5, 0], [41, 0.5, 0.9, 0.6, 0.6, 1.8, 0]], [1.0, 0.18],
                 id="pedestrian just behind a car"),
    pytest.param([[8, 0, 0.8, 4.5, 1.9, 1.5, 0], [60, 0.0, 0.9, 0.6, 0.6, 1.8, 0]], [1.0, 1.0],
                 id="pedestrian far behind a low car"),
    # a quarter of the azimuth hidden, in the shadow up to 1.28 m of 1.6 m: 1 - 0.26 * 0.8
    pytest.param([[20, 0, 0.8, 1.0, 1.0, 1.6, 0], [30, 1.2, 0.8, 4.5, 1.9, 1.6, 0]], [1.0, 0.79],
                 id="partly hidden"),
])
def test_visibility(rows, expect):
    boxes = _boxes(rows)
    vis, dtheta, width = sensor.visibility(boxes, np.ones(boxes.shape[:2], bool), 1440, 2.2)
    np.testing.assert_allclose(vis[0], expect, atol=0.05)
    assert np.all(width[0] > 0)


def test_visible_side_offset_points_to_the_visible_part():
    # a pole at y = -0.6 hides the right part of the car: the visible centroid is to the left
    boxes = _boxes([[10, -0.6, 1.0, 0.4, 0.4, 3.0, 0], [20, 0, 0.8, 1.9, 4.5, 1.6, 0]])
    vis, dtheta, _ = sensor.visibility(boxes, np.ones((1, 2), bool), 1440, 2.2)
    assert 0.2 < vis[0, 1] < 0.95
    assert dtheta[0, 1] > 0


def test_points_fall_with_range():
    rng = np.random.default_rng(0)
    r = np.array([[10.0, 20.0, 40.0, 70.0]])
    width = 4.5 / r
    pts = sensor.point_counts(rng, r, width, np.full(4, 1.6), np.ones((1, 4)), np.ones(4), 8e4)
    assert np.all(np.diff(pts[0]) < 0)
    assert 500 < pts[0, 1] < 3000 and 10 < pts[0, 3] < 300
    assert sensor.point_counts(rng, r, width, np.full(4, 1.6), np.zeros((1, 4)), np.ones(4), 8e4).sum() == 0


# --- detector processes and profiles ---------------------------------------------------------

@pytest.mark.parametrize("tau", [2.0, 10.0, 30.0])
def test_ar1_is_stationary_with_the_right_correlation(tau):
    x = ar1(np.random.default_rng(1), (400, 2000), tau)
    assert x.std() == pytest.approx(1.0, abs=0.05)
    assert abs(x[0].std() - 1.0) < 0.1  # stationary from the first frame
    lag1 = np.mean(x[1:] * x[:-1])
    assert lag1 == pytest.approx(math.exp(-1.0 / tau), abs=0.03)


def test_episodes_have_the_requested_mean_length():
    on = episodes(np.random.default_rng(2), np.full((2000, 200), 0.01), 5.0)
    starts = (on[1:] & ~on[:-1]).sum()
    assert on.sum() / max(starts, 1) == pytest.approx(5.0, rel=0.15)
    assert on.mean() == pytest.approx(0.01 / (0.01 + 0.2), rel=0.15)


def test_profiles_are_complete_and_distinct():
    from importlib import resources

    table = tomllib.loads(resources.files("sttrack").joinpath(
        "configs/detector_profiles.toml").read_text())
    fields = {f.name for f in dataclasses.fields(DetectorProfile)}
    for name in ("strong", "weak"):
        assert set(table[name]) == fields
    assert DetectorProfile.named("strong") != DetectorProfile.named("weak")
    with pytest.raises(InputError, match="unknown detector profile"):
        DetectorProfile.named("perfect")


@pytest.mark.parametrize(("change", "message"), [
    pytest.param({"detect_p_max": (1.5, 0.9, 0.9)}, "detect_p_max", id="probability above 1"),
    pytest.param({"center_white_sigma_m": (-0.1, 0.1, 0.1)}, "non-negative", id="negative sigma"),
    pytest.param({"ghost_life_frames": (5, 2)}, "ghost_life_frames", id="empty life range"),
])
def test_profile_validation(change, message):
    base = DetectorProfile.named("strong").to_dict()
    base.update({k: list(v) for k, v in change.items()})
    with pytest.raises(InputError, match=message):
        DetectorProfile.from_dict(base)
