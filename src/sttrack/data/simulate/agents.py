"""Agent dynamics: car-following vehicles on paths and pedestrians on waypoint polylines (numba).

Vehicles follow the Intelligent Driver Model (Treiber et al. 2000),
``a = a_max [1 - (v / v0)^4 - (s*(v, dv) / gap)^2]`` with ``s* = s0 + v T + v dv / (2 sqrt(a_max b))``,
against the nearest agent ahead in their corridor (vehicles, cyclists, pedestrians on the road),
red and yellow signals (a virtual stopped leader at the stop line, with a yellow dilemma-zone
rule), the speed limit of turns (braking toward ``sqrt(a_lat R)`` before the arc) and left-turn
yielding to oncoming traffic. Accelerations are jerk-limited, so braking and pulling away are
smooth. The state is integrated exactly for piecewise-constant acceleration, so the recorded
``(s, v, a)`` are the exact position, first and second derivative of the trajectory at each
step; :func:`path_states` maps them to map-frame positions, velocities and accelerations through
the analytic path geometry.

Pedestrians walk each leg of their polyline with a trapezoid-like speed profile, stop at every
waypoint (dwell), and wait at the curb for the walk signal (the crossed road red and enough green
left on their own road) before crossing.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sttrack.data.simulate.world import FAR, KIND_CYCLIST, VehiclePaths, Walkers

_JERK_UP = 2.5
_JERK_DOWN = 6.0
_JERK_EMERGENCY = 25.0
_B_MAX = 8.0
_YELLOW_STOP_DECEL = 3.0
_LOOKAHEAD_M = 90.0
_LATERAL_M = 3.0  # >= the widest corridor half-width (0.5 * (w_i + w_j) + 0.35)


@numba.njit(cache=True)
def _resort(order: np.ndarray, keys: np.ndarray) -> None:
    """Insertion sort of ``order`` by ``keys[order]``, in place (fast when nearly sorted)."""
    for k in range(1, len(order)):
        item = order[k]
        key = keys[item]
        m = k - 1
        while m >= 0 and keys[order[m]] > key:
            order[m + 1] = order[m]
            m -= 1
        order[m + 1] = item


@numba.njit(cache=True, inline="always")
def _offset_along(dx_world: float, dy_world: float, cos_h: float, sin_h: float) -> tuple[float, float]:
    """A world-frame offset expressed along a heading: (ahead, to the left)."""
    return cos_h * dx_world + sin_h * dy_world, -sin_h * dx_world + cos_h * dy_world


@numba.njit(cache=True, inline="always")
def _smooth(u: float) -> tuple[float, float, float]:
    """Quintic smoothstep and its first two derivatives on [0, 1] (constant outside)."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    return (u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - 2.0 * u + u2),
            60.0 * u * (1.0 - 3.0 * u + 2.0 * u2))


@numba.njit(cache=True)
def _pose(p0x: float, p0y: float, h0: float, len0: float, kappa: float, len1: float, d0: float,
          dd: float, s_c: float, len_c: float, s: float, v: float, a: float
          ) -> tuple[float, float, float, float, float, float, float]:
    """Position, heading, velocity and acceleration at arc length s with speed v and accel a."""
    c0, s0 = math.cos(h0), math.sin(h0)
    if s < len0 or len1 <= 0.0:
        q, q1, q2 = _smooth((s - s_c) / len_c)
        d = d0 + dd * q
        d_s = dd * q1 / len_c
        d_ss = dd * q2 / (len_c * len_c)
        x = p0x + s * c0 - d * s0
        y = p0y + s * s0 + d * c0
        tx, ty = c0 - d_s * s0, s0 + d_s * c0
        vx, vy = v * tx, v * ty
        ax = a * tx - v * v * d_ss * s0
        ay = a * ty + v * v * d_ss * c0
        return x, y, h0 + math.atan(d_s), vx, vy, ax, ay
    d_end = d0 + dd * _smooth((len0 - s_c) / len_c)[0]
    ax0 = p0x + len0 * c0 - d_end * s0
    ay0 = p0y + len0 * s0 + d_end * c0
    if s < len0 + len1:
        sig = s - len0
        phi = h0 + kappa * sig
        cp, sp = math.cos(phi), math.sin(phi)
        x = ax0 + (sp - s0) / kappa
        y = ay0 - (cp - c0) / kappa
        return (x, y, phi, v * cp, v * sp, a * cp - kappa * v * v * sp,
                a * sp + kappa * v * v * cp)
    phi = h0 + kappa * len1
    cp, sp = math.cos(phi), math.sin(phi)
    bx = ax0 + (sp - s0) / kappa
    by = ay0 - (cp - c0) / kappa
    rest = s - len0 - len1
    return bx + rest * cp, by + rest * sp, phi, v * cp, v * sp, a * cp, a * sp


@numba.njit(cache=True)
def _simulate_vehicles(p0: np.ndarray, h0: np.ndarray, len0: np.ndarray, kappa: np.ndarray,
                       len1: np.ndarray, d0: np.ndarray, dd: np.ndarray, s_c: np.ndarray,
                       len_c: np.ndarray, s_init: np.ndarray, v_init: np.ndarray,
                       v_des: np.ndarray, v_turn: np.ndarray, a_max: np.ndarray,
                       b_comf: np.ndarray, headway: np.ndarray, gap_min: np.ndarray,
                       s_stop: np.ndarray, road: np.ndarray, approach: np.ndarray,
                       go_step: np.ndarray, length: np.ndarray, width: np.ndarray,
                       kind: np.ndarray, signal: np.ndarray, ped_xy: np.ndarray,
                       ped_on_road: np.ndarray, dt: float, steps: int
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(h0)
    road_peds = np.empty(ped_xy.shape[1], np.int64)
    s_out = np.empty((steps, n))
    v_out = np.empty((steps, n))
    a_out = np.empty((steps, n))
    s = s_init.copy()
    v = v_init.copy()
    acc = np.zeros(n)
    committed = np.zeros(n, dtype=np.bool_)
    started = go_step <= 0
    px = np.empty(n)
    py = np.empty(n)
    ph = np.empty(n)
    order_x = np.arange(n)
    order_y = np.arange(n)
    sorted_x = np.empty(n)
    sorted_y = np.empty(n)
    for t in range(steps):
        n_ped = 0
        for p in range(ped_xy.shape[1]):
            if ped_on_road[t, p]:
                road_peds[n_ped] = p
                n_ped += 1
        for i in range(n):
            r = _pose(p0[i, 0], p0[i, 1], h0[i], len0[i], kappa[i], len1[i], d0[i], dd[i],
                      s_c[i], len_c[i], s[i], v[i], acc[i])
            px[i], py[i], ph[i] = r[0], r[1], r[2]
        for i in range(n):
            s_out[t, i] = s[i]
            v_out[t, i] = v[i]
        # candidates for the leader search: vehicles sorted along x and along y (positions
        # change little per step, so an insertion sort of the previous order is ~linear)
        _resort(order_x, px)
        _resort(order_y, py)
        for k in range(n):
            sorted_x[k] = px[order_x[k]]
            sorted_y[k] = py[order_y[k]]
        for i in range(n):
            ci, si = math.cos(ph[i]), math.sin(ph[i])
            if not started[i]:
                # parked: pull out at go_step once no vehicle approaches in the target lane
                clear = t >= go_step[i]
                if clear:
                    for j in range(n):
                        if j == i:
                            continue
                        dx, dy = _offset_along(px[j] - px[i], py[j] - py[i], ci, si)
                        # gap acceptance: nobody beside or within 1.2 s (+5 m) behind
                        if -(5.0 + 1.2 * v[j]) < dx < 7.0 and abs(dy + d0[i]) < 2.0 and math.cos(
                                ph[j] - ph[i]) > 0.5:
                            clear = False
                            break
                if not clear:
                    acc[i] = 0.0
                    a_out[t, i] = 0.0
                    continue
                started[i] = True
            gap = FAR
            v_lead = 0.0
            # bounding box of the corridor ahead (LOOKAHEAD long, +-LATERAL wide); scan the
            # vehicles inside its extent along the axis that holds fewer of them
            fx, fy = _LOOKAHEAD_M * ci, _LOOKAHEAD_M * si
            ex, ey = _LATERAL_M * abs(si), _LATERAL_M * abs(ci)
            lo_x = np.searchsorted(sorted_x, px[i] + min(0.0, fx) - ex)
            hi_x = np.searchsorted(sorted_x, px[i] + max(0.0, fx) + ex)
            lo_y = np.searchsorted(sorted_y, py[i] + min(0.0, fy) - ey)
            hi_y = np.searchsorted(sorted_y, py[i] + max(0.0, fy) + ey)
            use_x = hi_x - lo_x <= hi_y - lo_y
            lo, hi = (lo_x, hi_x) if use_x else (lo_y, hi_y)
            for k in range(lo, hi):
                j = order_x[k] if use_x else order_y[k]
                if j == i:
                    continue
                dxw = px[j] - px[i]
                dyw = py[j] - py[i]
                if abs(dxw) > _LOOKAHEAD_M or abs(dyw) > _LOOKAHEAD_M:
                    continue
                dx = ci * dxw + si * dyw
                if dx <= 0.0:
                    continue
                dy = -si * dxw + ci * dyw
                cos_dh = math.cos(ph[j] - ph[i])
                if kind[j] == KIND_CYCLIST and kind[i] != KIND_CYCLIST:
                    lat = 0.5 * (width[i] + width[j]) + 0.05  # pass cyclists closely
                else:
                    lat = 0.5 * (width[i] + width[j]) + 0.35
                if abs(dy) > lat or cos_dh < 0.3:
                    continue
                g = dx - 0.5 * (length[i] + length[j])
                if g < gap:
                    gap = g
                    v_lead = v[j] * cos_dh
            for q in range(n_ped):
                p = road_peds[q]
                dxw = ped_xy[t, p, 0] - px[i]
                dyw = ped_xy[t, p, 1] - py[i]
                if abs(dxw) > 40.0 or abs(dyw) > 40.0:
                    continue
                dx = ci * dxw + si * dyw
                if dx <= 0.0:
                    continue
                dy = -si * dxw + ci * dyw
                if abs(dy) > 0.5 * width[i] + 0.8:
                    continue
                g = dx - 0.5 * length[i] - 0.5
                if g < gap:
                    gap = g
                    v_lead = 0.0
            # signals: a virtual stopped leader at the stop line
            if s_stop[i] > -0.5 * FAR and not committed[i]:
                dist = s_stop[i] - (s[i] + 0.5 * length[i])
                if dist < -0.5:
                    committed[i] = True
                else:
                    state = signal[t, road[i]]
                    stop = state == 2
                    if state == 1:
                        need = v[i] * v[i] / (2.0 * max(dist, 0.1))
                        if need < _YELLOW_STOP_DECEL:
                            stop = True
                        else:
                            committed[i] = True
                    if stop and dist < gap:
                        gap = max(dist, 0.05)
                        v_lead = 0.0
            # left turns yield to oncoming traffic about to cross
            if kappa[i] > 0.0 and s[i] < len0[i] and len0[i] - s[i] < 4.0 + v[i] * 1.5:
                opp = (approach[i] + 2) % 4
                for j in range(n):
                    if approach[j] != opp or j == i or s_stop[j] < -0.5 * FAR:
                        continue
                    dist_j = s_stop[j] - s[j]
                    if -25.0 < dist_j < 45.0 and v[j] > 1.0 and kappa[j] <= 0.0:
                        g = len0[i] - s[i] - 0.5 * length[i]
                        if g < gap:
                            gap = max(g, 0.05)
                            v_lead = 0.0
                        break
            if dd[i] != 0.0 and d0[i] == 0.0 and s[i] < s_c[i] <= s[i] + v[i] * dt + 1.0:
                # about to change lanes: wait (move the start) while the target lane is taken
                for j in range(n):
                    if j == i:
                        continue
                    dx, dy = _offset_along(px[j] - px[i], py[j] - py[i], ci, si)
                    if (-(6.0 + 1.5 * v[j]) < dx < 10.0 + v[i]
                            and abs(dy - dd[i]) < 0.5 * (width[i] + width[j]) + 0.3
                            and math.cos(ph[j] - ph[i]) > 0.5):
                        s_c[i] = s[i] + v[i] * dt + 1.0
                        break
            vd = v_des[i]
            if s[i] >= len0[i] and s[i] < len0[i] + len1[i]:
                vd = min(vd, v_turn[i])
            vi = v[i]
            b = b_comf[i]
            am = a_max[i]
            a_des = am * (1.0 - (vi / vd) ** 4)
            if gap < 0.5 * FAR:
                s_star = gap_min[i] + max(0.0, vi * headway[i] + vi * (vi - v_lead)
                                          / (2.0 * math.sqrt(am * b)))
                a_des -= am * (s_star / max(gap, 0.05)) ** 2
            if s[i] < len0[i] and len1[i] > 0.0 and vi > v_turn[i]:
                d_turn = len0[i] - s[i]
                a_curve = (v_turn[i] * v_turn[i] - vi * vi) / (2.0 * max(d_turn, 1.0))
                if a_curve < -0.6 * b:  # brake for the turn only when it is time to
                    a_des = min(a_des, a_curve)
            a_des = max(-_B_MAX, min(am, a_des))
            a_prev = acc[i]
            if a_des > a_prev:
                a_new = min(a_des, a_prev + _JERK_UP * dt)
            else:
                jerk = _JERK_EMERGENCY if a_des < -b - 1.0 else _JERK_DOWN
                a_new = max(a_des, a_prev - jerk * dt)
            v_new = vi + a_new * dt
            if v_new < 0.0:
                a_new = -vi / dt
                v_new = 0.0
            s[i] += vi * dt + 0.5 * a_new * dt * dt
            v[i] = v_new
            acc[i] = a_new
            a_out[t, i] = a_new
    return s_out, v_out, a_out


@numba.njit(cache=True)
def _path_states(p0: np.ndarray, h0: np.ndarray, len0: np.ndarray, kappa: np.ndarray,
                 len1: np.ndarray, d0: np.ndarray, dd: np.ndarray, s_c: np.ndarray,
                 len_c: np.ndarray, s: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    steps, n = s.shape
    out = np.empty((steps, n, 7))
    for t in range(steps):
        for i in range(n):
            r = _pose(p0[i, 0], p0[i, 1], h0[i], len0[i], kappa[i], len1[i], d0[i], dd[i],
                      s_c[i], len_c[i], s[t, i], v[t, i], a[t, i])
            for k in range(7):
                out[t, i, k] = r[k]
    return out


def simulate_vehicles(paths: VehiclePaths, signal: np.ndarray, ped_xy: np.ndarray, dt_s: float,
                      ped_on_road: np.ndarray | None = None) -> np.ndarray:
    """Runs the traffic simulation.

    Args:
        paths: N vehicles.
        signal: (S, 2) int8 signal state per step and road.
        ped_xy: (S, P, 2) pedestrian map positions per step (obstacles on the road).
        dt_s: step.
        ped_on_road: (S, P) bool: pedestrians that can be in a vehicle's way (default: all).

    Returns:
        (S, N, 7) map-frame ``x, y, heading, vx, vy, ax, ay`` per step.
    """
    steps = len(signal)
    if len(paths) == 0:
        return np.zeros((steps, 0, 7))
    # lane changes may start later than planned (gap acceptance moves s_c forward; poses before
    # the start do not depend on s_c, so the recorded states stay exact)
    s_c = paths.s_c.copy()
    s, v, a = _simulate_vehicles(
        paths.p0, paths.h0, paths.len0, paths.kappa, paths.len1, paths.d0, paths.dd, s_c,
        paths.len_c, paths.s_init, paths.v_init, paths.v_des, paths.v_turn, paths.a_max,
        paths.b_comf, paths.headway_s, paths.gap_min_m, paths.s_stop, paths.road,
        paths.approach, paths.go_step, paths.length, paths.width, paths.kind,
        signal, np.ascontiguousarray(ped_xy, np.float64),
        np.ones(ped_xy.shape[:2], np.bool_) if ped_on_road is None else
        np.ascontiguousarray(ped_on_road, np.bool_), dt_s, steps)
    return _path_states(paths.p0, paths.h0, paths.len0, paths.kappa, paths.len1, paths.d0,
                        paths.dd, s_c, paths.len_c, s, v, a)


@numba.njit(cache=True)
def _simulate_walkers(wp: np.ndarray, nwp: np.ndarray, dwell: np.ndarray, wait_road: np.ndarray,
                      v_des: np.ndarray, heading0: np.ndarray, green_left: np.ndarray, dt: float,
                      steps: int) -> np.ndarray:
    n = len(v_des)
    out = np.empty((steps, n, 7))
    a_max = 0.7
    b_stop = 0.6
    jerk = 2.0
    for i in range(n):
        k = 0
        sl = 0.0
        v = 0.0
        a = 0.0
        moving = False
        wait = dwell[i, 0]
        heading = heading0[i]
        legs = nwp[i] - 1
        if legs > 0:
            heading = math.atan2(wp[i, 1, 1] - wp[i, 0, 1], wp[i, 1, 0] - wp[i, 0, 0])
        for t in range(steps):
            if k < legs:
                ux = wp[i, k + 1, 0] - wp[i, k, 0]
                uy = wp[i, k + 1, 1] - wp[i, k, 1]
                leg = math.sqrt(ux * ux + uy * uy)
                ux /= max(leg, 1e-9)
                uy /= max(leg, 1e-9)
            else:
                ux, uy, leg = 0.0, 0.0, 0.0
            if k < legs and not moving:
                wait -= dt
                if wait <= 0.0:
                    r = wait_road[i, k]
                    if r < 0 or green_left[t, 1 - r] >= leg / v_des[i] + 2.0:
                        moving = True
                        heading = math.atan2(uy, ux)
            px = wp[i, k, 0] + sl * ux
            py = wp[i, k, 1] + sl * uy
            out[t, i, 0] = px
            out[t, i, 1] = py
            out[t, i, 2] = heading
            out[t, i, 3] = v * ux
            out[t, i, 4] = v * uy
            if moving:
                rem = leg - sl
                v_cmd = min(v_des[i], math.sqrt(2.0 * b_stop * max(rem, 0.0)))
                a_des = max(-1.5, min(a_max, (v_cmd - v) / 0.6))
                a_new = max(a - jerk * dt, min(a + jerk * dt, a_des))
                if v + a_new * dt < 0.0:
                    a_new = -v / dt
                out[t, i, 5] = a_new * ux
                out[t, i, 6] = a_new * uy
                sl += v * dt + 0.5 * a_new * dt * dt
                v += a_new * dt
                a = a_new
                if leg - sl < 0.05:
                    k += 1
                    sl = 0.0
                    v = 0.0
                    a = 0.0
                    moving = False
                    wait = dwell[i, k] if k < dwell.shape[1] else 0.0
            else:
                out[t, i, 5] = 0.0
                out[t, i, 6] = 0.0
    return out


def simulate_walkers(walkers: Walkers, green_left: np.ndarray, dt_s: float) -> np.ndarray:
    """Runs the pedestrians.

    Args:
        walkers: P pedestrians.
        green_left: (S, 2) remaining green seconds per step and road.
        dt_s: step.

    Returns:
        (S, P, 7) map-frame ``x, y, heading, vx, vy, ax, ay`` per step.
    """
    steps = len(green_left)
    if len(walkers) == 0:
        return np.zeros((steps, 0, 7))
    return _simulate_walkers(walkers.waypoints, walkers.num_waypoints, walkers.dwell_s,
                             walkers.wait_road, walkers.v_des, walkers.heading0,
                             np.ascontiguousarray(green_left, np.float64), dt_s, steps)
