"""Unit tests of the simulator's parts: path geometry, traffic and pedestrian dynamics, signals,
visibility, and the detector's random processes."""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
import pytest

from sttrack.data.simulate import DetectorProfile, SimConfig, agents, core, scene_seed, sensor, world
from sttrack.data.simulate.detector import ar1, episodes
from sttrack.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


# --- curves: pieces, transitions, parallels -----------------------------------------------

def _corner_curve():
    pts = np.array([[0.0, 0.0], [40.0, 0.0], [70.0, 25.0], [70.0, 80.0], [20.0, 120.0]])
    return world.rounded_polyline(pts, frac=0.9)


def test_rounded_polyline_is_continuous_with_stepped_curvature():
    curve, vertex_s = _corner_curve()
    xe, ye, he = world.advance(curve.x, curve.y, curve.h, curve.k, curve.length)
    # every piece starts where the previous one ends, with the same heading
    np.testing.assert_allclose(xe[:-1], curve.x[1:], atol=1e-9)
    np.testing.assert_allclose(ye[:-1], curve.y[1:], atol=1e-9)
    np.testing.assert_allclose(he[:-1], curve.h[1:], atol=1e-12)
    # the curvature ramps in steps of a third of its peak (no jump from 0 to the peak)
    k = np.concatenate([[0.0], curve.k, [0.0]])
    assert np.abs(np.diff(k)).max() <= np.abs(curve.k).max() / 3 + 1e-12
    # the curve ends at the last vertex, heading along the last segment
    x, y, h = curve.end_pose()
    assert math.hypot(x - 20.0, y - 120.0) < 1e-4  # tangent lengths from a table
    assert math.isclose(h, math.atan2(40.0, -50.0), abs_tol=1e-9)
    assert vertex_s[-1] == pytest.approx(curve.total)


@pytest.mark.parametrize("lateral", [-3.5, 2.0])
def test_offset_curve_is_parallel(lateral):
    curve, _ = _corner_curve()
    par = curve.offset(lateral)
    s = np.linspace(0.0, curve.total, 200)
    x, y, h = curve.pose_at(s)
    # stations map piecewise linearly: same piece, scaled length
    st, stp = curve.starts, par.starts
    j = np.clip(np.searchsorted(st, s, side="right") - 1, 0, len(st) - 1)
    s_par = stp[j] + (s - st[j]) * (1.0 - curve.k[j] * lateral)
    xp, yp, hp = par.pose_at(s_par)
    np.testing.assert_allclose(xp, x - lateral * np.sin(h), atol=1e-6)
    np.testing.assert_allclose(yp, y + lateral * np.cos(h), atol=1e-6)
    np.testing.assert_allclose(hp, h, atol=1e-9)


def test_reversed_curve_runs_back():
    curve, _ = _corner_curve()
    back = curve.reversed()
    assert back.total == pytest.approx(curve.total)
    s = np.linspace(0.0, curve.total, 50)
    x, y, h = curve.pose_at(s)
    xb, yb, hb = back.pose_at(curve.total - s)
    np.testing.assert_allclose(xb, x, atol=1e-6)
    np.testing.assert_allclose(yb, y, atol=1e-6)
    np.testing.assert_allclose(np.cos(hb - h), -1.0, atol=1e-9)


# --- motion on curves: velocity and acceleration are the exact derivatives ------------------

def _flat(curve):
    pc_s, pc_x, pc_y, pc_h, pc_k, _, off = agents.flatten([curve])
    return pc_s, pc_x, pc_y, pc_h, pc_k


def _at(flat, s, v, a, lateral):
    j = int(np.clip(np.searchsorted(flat[0], s, side="right") - 1, 0, len(flat[0]) - 1))
    return np.array(agents.pose(*flat, j, s, *lateral, v, a))


CURVES = {
    "straight": world.Curve.from_pieces(1.0, 2.0, 0.3, np.zeros(1), np.array([500.0])),
    "arc": world.Curve.from_pieces(0.0, 0.0, -1.0, np.array([1 / 12.0]), np.array([200.0])),
    "transition": _corner_curve()[0],
}
LATERAL = {  # d0, dd, s_c, len_c
    "none": (0.0, 0.0, 0.0, 1.0),
    "lane change": (0.0, -3.5, 10.0, 40.0),
    "constant offset": (-1.2, 0.0, 0.0, 1.0),
}


@pytest.mark.parametrize("lateral", list(LATERAL))
@pytest.mark.parametrize(("curve", "s0"), [
    pytest.param("straight", 25.0, id="straight"),
    pytest.param("arc", 25.0, id="arc"),
    pytest.param("transition", 45.0, id="inside a corner transition"),
    pytest.param("transition", 30.0, id="during a lane change in a corner"),
])
def test_pose_derivatives_are_exact(curve, s0, lateral):
    flat = _flat(CURVES[curve])
    lat = LATERAL[lateral]
    v0, a0, h = 4.0, 0.7, 1e-4

    def at(t):
        return _at(flat, s0 + v0 * t + 0.5 * a0 * t * t, v0 + a0 * t, a0, lat)

    mid, before, after = at(0.0), at(-h), at(h)
    np.testing.assert_allclose((after[:2] - before[:2]) / (2 * h), mid[3:5], atol=1e-5)
    np.testing.assert_allclose((after[3:5] - before[3:5]) / (2 * h), mid[5:7], atol=1e-4)
    # the heading is the direction of motion
    assert math.isclose(math.atan2(mid[4], mid[3]), mid[2] - 2 * math.pi * round(
        mid[2] / (2 * math.pi)), abs_tol=1e-9)


def test_centripetal_acceleration_on_an_arc():
    flat = _flat(CURVES["arc"])
    r = _at(flat, 30.0, 6.0, 0.0, LATERAL["none"])
    assert math.hypot(r[5], r[6]) == pytest.approx(36.0 / 12.0, rel=1e-9)


# --- the simulated world: true tracks are smooth and exact ----------------------------------

@pytest.fixture(scope="module")
def worlds():
    cfg = SimConfig.for_profile("strong", frames=120)
    out = []
    for i in range(2):
        rng = np.random.default_rng(np.random.SeedSequence(scene_seed(31, i)).spawn(3)[0])
        out.append(core._simulate_world(rng, cfg, 80, 120))
    return out


def _trapezoid_error(states, keep=None, dt=0.1):
    """Max |finite-difference velocity - mean of the two recorded velocities| (of agents ``keep``)."""
    fd = np.diff(states[..., :2], axis=0) / dt
    mean_v = 0.5 * (states[1:, :, 3:5] + states[:-1, :, 3:5])
    err = np.abs(fd - mean_v)
    return (err if keep is None else err[:, keep]).max()


def test_true_motion_is_the_exact_derivative_of_the_true_track(worlds):
    for vehicles, _, _, veh, ped in worlds:
        # positions integrate the recorded velocities (trapezoid rule, exact up to the curvature
        # and acceleration changes within a step)
        assert _trapezoid_error(veh, vehicles.dd == 0.0) < 0.05
        assert _trapezoid_error(veh) < 0.15  # lateral offsets in bends: speed steps v dk d
        assert _trapezoid_error(ped) < 0.02
        # speeds integrate the recorded tangential accelerations exactly (piecewise-constant
        # acceleration) on paths without a lateral offset change; during lane changes and
        # pull-outs in bends the speed steps by v * dk * d at curvature steps (a known limit)
        speed = np.hypot(veh[..., 3], veh[..., 4])
        tang = (veh[..., 3] * veh[..., 5] + veh[..., 4] * veh[..., 6]) / np.maximum(speed, 1e-9)
        err = np.abs(np.diff(speed, axis=0) / 0.1 - tang[:-1])
        plain = (speed[:-1] > 0.5) & (vehicles.dd == 0.0)[None, :]
        assert err[plain].max() < 1e-6
        assert err[speed[:-1] > 0.5].max() < 2.5
        # no speed snaps for pedestrians: speed changes stay within their acceleration ramps
        ped_speed = np.hypot(ped[..., 3], ped[..., 4])
        assert np.abs(np.diff(ped_speed, axis=0)).max() <= 1.5 * 0.1 + 1e-9


def test_headings_follow_the_direction_of_motion(worlds):
    for _, _, _, veh, ped in worlds:
        for states in (veh, ped):
            speed = np.hypot(states[..., 3], states[..., 4])
            moving = speed > 0.3
            motion = np.arctan2(states[..., 4], states[..., 3])
            diff = np.angle(np.exp(1j * (motion - states[..., 2])))
            assert np.abs(diff[moving]).max() < 1e-6


def test_vehicles_do_not_drive_through_each_other(worlds):
    from sttrack.geometry.iou import bev_intersection

    for vehicles, _, _, veh, _ in worlds:
        boxes = np.zeros((len(vehicles), 7))
        boxes[:, 3], boxes[:, 4], boxes[:, 5] = vehicles.length, vehicles.width, vehicles.height
        worst = 0.0
        for t in range(80, len(veh), 4):
            b = boxes.copy()
            b[:, 0:2] = veh[t, :, :2]
            b[:, 6] = veh[t, :, 2]
            area = bev_intersection(b, b)
            np.fill_diagonal(area, 0.0)
            # cars on the legs (conflicts inside the junction box between signal groups and
            # cars passing cyclists closely are known gaps, see docs/simulator.md)
            cars = (vehicles.kind == world.KIND_CAR) & (np.hypot(b[:, 0], b[:, 1]) > 35.0)
            worst = max(worst, float(area[np.ix_(cars, cars)].max()))
        assert worst < 0.5  # m^2: at most a brush of corners


def test_world_has_turning_traffic_and_pedestrian_ramps(worlds):
    for _, _, _, veh, ped in worlds:
        speed = np.hypot(veh[..., 3], veh[..., 4])
        moving = speed > 1.0
        yaw_rate = np.abs(np.diff(np.unwrap(veh[..., 2], axis=0), axis=0)) / 0.1
        assert yaw_rate[moving[1:]].max() > 0.3  # turns at the junction (~v / 10 m)
        lat = np.abs(veh[..., 3] * veh[..., 6] - veh[..., 4] * veh[..., 5]) / np.maximum(speed, 1e-9)
        assert lat[moving].max() > 1.5  # v^2 / r in turns
        acc = np.hypot(ped[..., 5], ped[..., 6])
        walking = np.hypot(ped[..., 3], ped[..., 4]) > 0.2
        assert 0.0 < acc[walking].max() <= 5.0  # ramps plus v^2 / r at tight (~1 m) corners
        assert (acc[walking] > 0.3).mean() > 0.05


# --- traffic ----------------------------------------------------------------------------------

def _paths(n, s0, v_init, v_des, s_stop=None, length=4.5, curve=None):
    z = np.zeros(n)
    c = curve if curve is not None else world.Curve.from_pieces(
        0.0, 0.0, 0.0, np.zeros(1), np.array([world.FAR]))
    return world.VehiclePaths(
        curves=[c], curve=np.zeros(n, np.int64), d0=z.copy(), dd=z.copy(), s_c=z.copy(),
        len_c=np.ones(n), s_init=np.asarray(s0, float) * np.ones(n),
        v_init=np.asarray(v_init, float) * np.ones(n),
        v_des=np.asarray(v_des, float) * np.ones(n), a_lat=np.full(n, 2.5), a_max=np.full(n, 1.5),
        b_comf=np.full(n, 2.0), headway_s=np.full(n, 1.5), gap_min_m=np.full(n, 2.0),
        s_stop=np.full(n, -world.FAR) if s_stop is None else np.asarray(s_stop, float),
        road=np.zeros(n, np.int64), approach=np.zeros(n, np.int64),
        oncoming=np.full(n, -1, np.int64), s_turn=np.full(n, -world.FAR),
        go_step=np.zeros(n, np.int64), length=np.full(n, length), width=np.full(n, 1.9),
        height=np.full(n, 1.5), kind=np.zeros(n, np.int64), lane_id=np.zeros(n, np.int64),
        lc_curve=np.full(n, -1, np.int64), lc_first=np.zeros(n, np.int64))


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


@pytest.mark.parametrize("curve", [
    pytest.param(None, id="straight road"),
    pytest.param(world.rounded_polyline(np.array([[0.0, 0.0], [60.0, 0.0], [120.0, 60.0],
                                                  [120.0, 900.0]]))[0], id="through a bend"),
])
def test_follower_keeps_its_distance(curve):
    # a slow leader 30 m ahead; the follower wants 15 m/s
    out = _run(_paths(2, [30.0, 0.0], [5.0, 12.0], [5.0, 15.0], curve=curve), 600)
    gap = np.hypot(out[:, 0, 0] - out[:, 1, 0], out[:, 0, 1] - out[:, 1, 1]) - 4.5
    assert gap.min() > 2.0
    assert np.hypot(out[-1, 1, 3], out[-1, 1, 4]) == pytest.approx(5.0, abs=0.2)


def test_vehicle_slows_for_a_curve():
    curve, _ = world.rounded_polyline(np.array([[0.0, 0.0], [150.0, 0.0], [150.0, 150.0]]),
                                      radius_max_m=15.0)
    out = _run(_paths(1, [0.0], 12.0, 12.0, curve=curve), 300)
    speed = np.hypot(out[:, 0, 3], out[:, 0, 4])
    lat = np.abs(out[:, 0, 3] * out[:, 0, 6] - out[:, 0, 4] * out[:, 0, 5]) / speed
    assert lat.max() < 2.5 * 1.15  # a_lat of the driver (curve pieces ramp)
    assert speed.min() < 7.0


def test_pedestrian_on_the_road_stops_traffic():
    steps = 200
    ped = np.zeros((steps, 1, 2))
    ped[:, 0] = [60.0, 0.0]
    out = agents.simulate_vehicles(_paths(1, [0.0], 10.0, 12.0), np.zeros((steps, 2), np.int8),
                                   ped, 0.1)
    assert out[:, 0, 0].max() + 2.25 < 60.0 - 0.3
    assert np.hypot(out[-1, 0, 3], out[-1, 0, 4]) < 0.1


# --- pedestrians --------------------------------------------------------------------------------

def _walker(points, stops, dwell, wait_group=None, cross=None, steps=400):
    curve, vs = world.rounded_polyline(np.asarray(points, float), frac=0.9)
    k = world._K_STOPS
    st = np.full((1, k), world.FAR)
    dw = np.full((1, k), world.FAR)
    wg = np.full((1, k), -1, np.int64)
    cr = np.zeros((1, k))
    stop_s = [vs[q] for q in stops]
    st[0, :len(stops)] = stop_s
    dw[0, :len(stops)] = dwell
    if wait_group is not None:
        wg[0, :len(stops)] = wait_group
    if cross is not None:
        cr[0, :len(stops)] = cross
    w = world.Walkers(curves=[curve], curve=np.zeros(1, np.int64), d0=np.zeros(1), stop_s=st,
                      dwell_s=dw, wait_group=wg, cross_m=cr, v_des=np.array([1.4]),
                      speed_factor=np.ones((steps, 1)), a_up=np.array([1.0]),
                      b_down=np.array([0.8]), length=np.ones(1), width=np.ones(1),
                      height=np.ones(1))
    return w, curve


def test_walker_stops_at_stops_without_speed_snaps():
    w, _ = _walker([[0, 0], [10, 0], [10, 10]], [0, 1, 2], [0.0, 3.0, world.FAR])
    out, _ = agents.simulate_walkers(w, np.zeros((400, 2)), 0.1)
    np.testing.assert_allclose(out[-1, 0, :2], [10, 10], atol=0.35)
    speed = np.hypot(out[:, 0, 3], out[:, 0, 4])
    still = speed == 0.0
    assert still.sum() >= 30 + 100  # the 3 s dwell and the end
    assert speed.max() <= 1.4 + 1e-9
    assert np.abs(np.diff(speed)).max() <= 1.5 * 0.1 + 1e-9  # ramps, no snap to zero
    acc = np.hypot(out[:, 0, 5], out[:, 0, 6])
    assert 0.4 < acc.max() < 2.0
    assert out[-1, 0, 2] == pytest.approx(math.pi / 2, abs=1e-6)


def test_walker_waits_for_the_walk_signal():
    # crossing a leg of group 1 needs group 0 green with enough time left
    w, _ = _walker([[0, 0], [0, 1], [0, 13]], [0, 1, 2], [0.0, 0.0, world.FAR],
                   wait_group=[-1, 1, -1], cross=[0.0, 12.0, 0.0], steps=300)
    green_left = np.zeros((300, 2))
    green_left[150:, 0] = 20.0
    out, on_road = agents.simulate_walkers(w, green_left, 0.1)
    assert np.abs(out[40:150, 0, 1] - 1.0).max() < 0.35  # waiting at the curb
    assert out[:150, 0, 1].max() < 1.35  # stops within 0.3 m of the curb point
    assert out[-1, 0, 1] == pytest.approx(13.0, abs=0.35)


# --- the map -------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_maps_have_curved_legs_at_random_angles_and_drivable_routes(seed):
    cfg = SimConfig()
    roads = world.build_road_map(np.random.default_rng(seed), cfg, 30.0)
    assert roads.legs in (3, 4)
    router = world.Router(roads, cfg)
    n_routes = 0
    for a in range(roads.legs):
        for b in range(roads.legs):
            if a == b:
                continue
            route = router.route(a, 0, b, 0)
            if route is not None:
                n_routes += 1
                conn = route.curve.trim(route.s_turn, route.s_exit)
                assert conn.min_radius() >= cfg.turn_radius_m[0] - 1e-9
        assert roads.centre[a].min_radius() >= world.ROAD_RADIUS_MIN_M - 1e-9
    assert n_routes >= roads.legs
    # headings at the junction are not a grid
    rel = np.rad2deg(np.diff(np.sort(roads.theta)))
    assert not np.allclose(rel, np.round(rel / 90.0) * 90.0, atol=0.5)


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


@pytest.mark.parametrize(("change", "message"), [
    pytest.param({"turn_radius_m": [-6.0, 25.0]}, "turn_radius_m", id="negative turn radius"),
    pytest.param({"turn_radius_m": [20.0, 30.0]}, "no drivable route", id="no turn fits"),
    pytest.param({"t_junction_prob": 1.5}, "t_junction_prob", id="probability above 1"),
    pytest.param({"ego_turn_prob": -0.1}, "ego_turn_prob", id="negative probability"),
    pytest.param({"pedestrian_accel_mps2": [0.0, 1.0]}, "pedestrian_accel_mps2",
                 id="zero pedestrian acceleration"),
    pytest.param({"leg_angle_jitter_deg": 50.0}, "leg_angle_jitter_deg", id="legs may overlap"),
    pytest.param({"road_bend_spacing_m": [5.0, 10.0]}, "road_bend_spacing_m",
                 id="bends without room"),
])
def test_world_settings_are_validated(change, message):
    with pytest.raises(InputError, match=message) as info:
        SimConfig.from_dict(change, where="world.toml")
    assert "\n" not in str(info.value) and "world.toml" in str(info.value)


def test_no_drivable_route_is_an_input_error(monkeypatch):
    cfg = SimConfig()
    roads = world.build_road_map(np.random.default_rng(0), cfg, 30.0)
    router = world.Router(roads, cfg)
    monkeypatch.setattr(router, "choose", lambda *args, **kwargs: None)
    with pytest.raises(InputError, match="no drivable route"):
        world.ego_path(np.random.default_rng(0), cfg, router, 50.0, 10.0)
