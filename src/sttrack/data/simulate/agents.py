"""Agent dynamics: car-following vehicles and pedestrians moving along curves (numba).

Every agent moves by arc length ``s(t)`` along a :class:`~sttrack.data.simulate.world.Curve`
(constant-curvature pieces) with a smooth lateral offset ``d(s)``; :func:`pose` maps ``(s, v, a)``
to the map-frame position, heading, velocity and acceleration through the analytic geometry (see
the formulas in :mod:`~sttrack.data.simulate.world`). The state is integrated exactly for
piecewise-constant acceleration, so the recorded ``(s, v, a)`` are the exact position, first and
(right) second derivative of the trajectory at each step.

Vehicles follow the Intelligent Driver Model (Treiber et al. 2000),
``a = a_max [1 - (v / v0)^4 - (s*(v, dv) / gap)^2]`` with ``s* = s0 + v T + v dv / (2 sqrt(a_max b))``,
against the nearest agent ahead on their own path (vehicles, cyclists, pedestrians on the road; a
candidate ahead is tested against the own path's pose at its distance, so leaders are found in
curves), red and yellow signals (a virtual stopped leader at the stop line, with a yellow
dilemma-zone rule), curve speed limits ``sqrt(a_lat / |k|)`` (braking toward them before the
curve) and left-turn yielding to oncoming traffic. Accelerations are jerk-limited. Cyclists
follow the same model but brake like riders: at most 4 m/s^2, reached at 8 m/s^3 (no emergency
stop of a car's 8 m/s^2 at 25 m/s^3).

Pedestrians walk their curve from stop to stop: a preferred speed that changes at random times,
acceleration and braking ramps of 0.5-1.5 m/s^2 (jerk-limited), a braking curve that ends exactly
at each stop (no speed snap), dwells, and waiting at the curb for the walk signal (the crossed
leg red and enough green left for the others) before crossing.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sttrack.data.simulate.world import (
    FAR,
    KIND_CYCLIST,
    Curve,
    VehiclePaths,
    Walkers,
    _segment_cumsum,
    poses_on_curves,
)

_JERK_UP = 2.5
_JERK_DOWN = 6.0
_JERK_EMERGENCY = 25.0
_B_MAX = 8.0
_B_MAX_CYCLIST = 4.0  # a bicycle's hard braking (harder pitches the rider over the bar)
_JERK_CYCLIST = 8.0  # how fast a rider gets to it
_YELLOW_STOP_DECEL = 3.0
_LOOKAHEAD_M = 90.0
_TABLE_M = 2.0  # spacing of the path tables of the leader search
_SAMPLE_M = 10.0  # path samples of the leader search (every 10 m up to the look-ahead)
_N_SAMPLES = 10
_CELL_M = 17.0  # grid cell: half a cell >= the distance of a leader to the nearest sample
_COS_GUARD = 1e-9  # cos(a) cos(b) + sin(a) sin(b) is within ~1e-15 of cos(a - b) (|a|, |b| < 100)
_BOUND_GUARD_M = 1e-6  # covers the rounding of _beside_path's bound (~1e-11 m)
_PED_JERK = 2.5
_PED_TAU_S = 0.4


def flatten(curves: list[Curve]) -> tuple[np.ndarray, ...]:
    """The pieces of many curves in flat arrays.

    Returns:
        (Q,) start arc length of each piece within its curve, x, y, h, k, int8 flag, and (C + 1,)
        offsets: curve ``c`` holds pieces ``off[c]:off[c + 1]``.
    """
    if not curves:
        z = np.zeros(0)
        return z, z, z, z, z, np.zeros(0, np.int8), np.zeros(1, np.int64)
    off = np.concatenate([[0], np.cumsum([len(c.k) for c in curves])]).astype(np.int64)
    starts = np.concatenate([c.starts for c in curves])
    cat = Curve.concat(curves)
    return (starts, cat.x, cat.y, cat.h, cat.k, np.ascontiguousarray(cat.flag, np.int8), off)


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


@numba.njit(cache=True, inline="always")
def _find(pc_s: np.ndarray, lo: int, hi: int, j: int, s: float) -> int:
    """Index of the piece of ``lo:hi`` holding arc length ``s``, searched from ``j``."""
    if j < lo or j >= hi:
        j = lo
    while j + 1 < hi and pc_s[j + 1] <= s:
        j += 1
    while j > lo and pc_s[j] > s:
        j -= 1
    return j


@numba.njit(cache=True, inline="always")
def _geometry(pc_s: np.ndarray, pc_x: np.ndarray, pc_y: np.ndarray, pc_h: np.ndarray,
              pc_k: np.ndarray, j: int, s: float, d0: float, dd: float, s_c: float, len_c: float
              ) -> tuple[float, float, float, float, float, float, float]:
    """Position, heading and the motion factors ``W`` and ``B`` on piece ``j`` at arc length ``s``.

    ``v = s' W`` and ``a = s'' W + s'^2 B`` (see :func:`pose`); the geometry depends on the arc
    length alone, so a state recorded after the speed is known reuses it.
    """
    sig = s - pc_s[j]
    k = pc_k[j]
    h = pc_h[j]
    u = 0.5 * k * sig
    sinc = 1.0 - u * u / 6.0 if abs(u) < 1e-6 else math.sin(u) / u
    chord = sig * sinc
    x = pc_x[j] + chord * math.cos(h + u)
    y = pc_y[j] + chord * math.sin(h + u)
    th = h + k * sig
    q, q1, q2 = _smooth((s - s_c) / len_c)
    d = d0 + dd * q
    d_s = dd * q1 / len_c
    d_ss = dd * q2 / (len_c * len_c)
    ct, st = math.cos(th), math.sin(th)
    g = 1.0 - k * d
    wx = g * ct - d_s * st
    wy = g * st + d_s * ct
    nk = k * g + d_ss
    bx = -2.0 * k * d_s * ct - nk * st
    by = -2.0 * k * d_s * st + nk * ct
    heading = th + math.atan2(d_s, g) if d_s != 0.0 else th
    return x - d * st, y + d * ct, heading, wx, wy, bx, by


@numba.njit(cache=True, inline="always")
def pose(pc_s: np.ndarray, pc_x: np.ndarray, pc_y: np.ndarray, pc_h: np.ndarray,
         pc_k: np.ndarray, j: int, s: float, d0: float, dd: float, s_c: float, len_c: float,
         v: float, a: float) -> tuple[float, float, float, float, float, float, float]:
    """Position, heading, velocity and acceleration on piece ``j`` at arc length ``s``.

    The lateral offset is ``d(s) = d0 + dd * smooth((s - s_c) / len_c)``.
    """
    x, y, heading, wx, wy, bx, by = _geometry(pc_s, pc_x, pc_y, pc_h, pc_k, j, s, d0, dd, s_c,
                                              len_c)
    return x, y, heading, v * wx, v * wy, a * wx + v * v * bx, a * wy + v * v * by


@numba.njit(cache=True, inline="always")
def _table_xy(tab_x: np.ndarray, tab_y: np.ndarray, tab_h: np.ndarray, t0: int, tn: int,
              s: float) -> tuple[float, float, float]:
    """Centre-line point and heading at arc length ``s`` from a curve's table.

    The table holds a point every ``_TABLE_M``; lookups interpolate linearly and continue straight
    beyond the end.
    """
    u = s / _TABLE_M
    if u < 0.0:
        u = 0.0
    k = int(u)
    if k >= tn - 1:
        last = t0 + tn - 1
        extra = s - (tn - 1) * _TABLE_M
        return (tab_x[last] + extra * math.cos(tab_h[last]),
                tab_y[last] + extra * math.sin(tab_h[last]), tab_h[last])
    f = u - k
    q = t0 + k
    return (tab_x[q] + f * (tab_x[q + 1] - tab_x[q]), tab_y[q] + f * (tab_y[q + 1] - tab_y[q]),
            tab_h[q] + f * (tab_h[q + 1] - tab_h[q]))


@numba.njit(cache=True, inline="always")
def _along_path(tab_x: np.ndarray, tab_y: np.ndarray, tab_h: np.ndarray, t0: int, tn: int,
                s: float, d0: float, dd: float, s_c: float, len_c: float, dist: float,
                wx: float, wy: float) -> tuple[float, float, float]:
    """Where a world point ``dist`` (straight line) ahead lies relative to the own path.

    Returns:
        Arc length ahead (chord-corrected), lateral offset from the path, path heading there.
    """
    sq = s + dist
    x, y, h = _table_xy(tab_x, tab_y, tab_h, t0, tn, sq)
    d = d0 + dd * _smooth((sq - s_c) / len_c)[0]
    ch, sh = math.cos(h), math.sin(h)
    ex, ey = wx - (x - d * sh), wy - (y + d * ch)
    return dist + ch * ex + sh * ey, -sh * ex + ch * ey, h


@numba.njit(cache=True, inline="always")
def _beside_path(tab_x: np.ndarray, tab_y: np.ndarray, tab_c: np.ndarray, tab_s: np.ndarray,
                 tab_dh: np.ndarray, t0: int, tn: int, sq: float, d0: float, dd: float,
                 s_c: float, len_c: float, wx: float, wy: float, lat: float) -> bool:
    """True where :func:`_along_path`'s lateral offset at ``sq`` certainly exceeds ``lat``.

    Without trigonometry: the interpolated heading lies within ``tab_dh`` of its table point's,
    so the offset along the point's unit normal is within ``tab_dh * |u|`` (``u`` the world point
    from the centre line) of the exact one; ``_BOUND_GUARD_M`` covers the rounding (~1e-11 m).
    False (not decided) beyond the table's end, where the lookup extrapolates.
    """
    u = sq / _TABLE_M
    if u < 0.0:
        u = 0.0
    k = int(u)
    if k >= tn - 1:
        return False
    f = u - k
    q = t0 + k
    ux = wx - (tab_x[q] + f * (tab_x[q + 1] - tab_x[q]))
    uy = wy - (tab_y[q] + f * (tab_y[q + 1] - tab_y[q]))
    d = d0 + dd * _smooth((sq - s_c) / len_c)[0]
    off = -tab_s[q] * ux + tab_c[q] * uy - d
    return abs(off) - (abs(ux) + abs(uy)) * tab_dh[q] - _BOUND_GUARD_M > lat


@numba.njit(cache=True, inline="always")
def _offset_along(dx_world: float, dy_world: float, cos_h: float, sin_h: float) -> tuple[float, float]:
    """A world-frame offset expressed along a heading: (ahead, to the left)."""
    return cos_h * dx_world + sin_h * dy_world, -sin_h * dx_world + cos_h * dy_world


@numba.njit(cache=True, inline="always")
def _record(out: np.ndarray, t: int, i: int, x: float, y: float, heading: float, wx: float,
            wy: float, bx: float, by: float, v: float, a: float) -> None:
    """Writes the state of :func:`pose` from its geometry, speed ``v`` and acceleration ``a``."""
    out[t, i, 0] = x
    out[t, i, 1] = y
    out[t, i, 2] = heading
    out[t, i, 3] = v * wx
    out[t, i, 4] = v * wy
    out[t, i, 5] = a * wx + v * v * bx
    out[t, i, 6] = a * wy + v * v * by


@numba.njit(cache=True)
def _simulate_vehicles(pc_s: np.ndarray, pc_x: np.ndarray, pc_y: np.ndarray, pc_h: np.ndarray,
                       pc_k: np.ndarray, off_lo: np.ndarray, off_hi: np.ndarray,
                       tab_x: np.ndarray, tab_y: np.ndarray, tab_h: np.ndarray,
                       tab_lo: np.ndarray, tab_n: np.ndarray, lc_lo: np.ndarray,
                       lc_hi: np.ndarray, lc_first: np.ndarray, lc_tab_lo: np.ndarray,
                       lc_tab_n: np.ndarray,
                       d0: np.ndarray, dd: np.ndarray, s_c: np.ndarray, len_c: np.ndarray,
                       s_init: np.ndarray, v_init: np.ndarray, v_des: np.ndarray,
                       a_lat: np.ndarray, a_max: np.ndarray, b_comf: np.ndarray,
                       headway: np.ndarray, gap_min: np.ndarray, s_stop: np.ndarray,
                       road: np.ndarray, approach: np.ndarray, oncoming: np.ndarray,
                       s_turn: np.ndarray, go_step: np.ndarray, length: np.ndarray,
                       width: np.ndarray, kind: np.ndarray, signal: np.ndarray,
                       left_phase: np.ndarray, ped_xy: np.ndarray, ped_on_road: np.ndarray,
                       dt: float, steps: int
                       ) -> np.ndarray:
    n = len(s_init)
    road_peds = np.empty(ped_xy.shape[1], np.int64)
    out = np.empty((steps, n, 7))
    s = s_init.copy()
    v = v_init.copy()
    acc = np.zeros(n)
    cur = off_lo.copy()
    committed = np.zeros(n, dtype=np.bool_)
    started = go_step <= 0
    px = np.empty(n)
    py = np.empty(n)
    ph = np.empty(n)
    gwx = np.empty(n)
    gwy = np.empty(n)
    gbx = np.empty(n)
    gby = np.empty(n)
    # the grid's buffers, grown when the vehicles spread over more cells: each cell's vehicles as
    # a list (head, then nxt) in ascending order, the heads reset after each step at the
    # occupied cells only; the visit stamps are unique per vehicle and step, so they never need
    # clearing
    head = np.full(0, -1, np.int64)
    cell_seen = np.zeros(0, np.int64)
    cell_of = np.empty(n, np.int64)
    nxt = np.empty(n, np.int64)
    cand = np.empty(n, np.int64)
    cph = np.empty(n)
    sph = np.empty(n)
    stamp_id = 0
    # the table's unit headings and the heading change to the next point, for bounds only (a
    # bound decides alone only where it is certain; the exact test runs otherwise)
    tab_c = np.cos(tab_h)
    tab_s = np.sin(tab_h)
    tab_dh = np.zeros(len(tab_h))
    for q in range(len(tab_h) - 1):
        tab_dh[q] = abs(tab_h[q + 1] - tab_h[q])
    for t in range(steps):
        n_ped = 0
        for p in range(ped_xy.shape[1]):
            if ped_on_road[t, p]:
                road_peds[n_ped] = p
                n_ped += 1
        for i in range(n):
            cur[i] = _find(pc_s, off_lo[i], off_hi[i], cur[i], s[i])
            if lc_lo[i] >= 0 and dd[i] != 0.0 and s[i] >= s_c[i] + len_c[i]:
                # lane change complete: continue on the target lane's own curve (same point,
                # same ground speed and acceleration: the base speed scales by g = 1 - k dd)
                j = cur[i]
                jt = lc_lo[i] + (j - lc_first[i])
                if lc_lo[i] <= jt < lc_hi[i]:
                    g = 1.0 - pc_k[j] * dd[i]
                    s[i] = pc_s[jt] + (s[i] - pc_s[j]) * g
                    v[i] *= g
                    acc[i] *= g
                    off_lo[i], off_hi[i], cur[i] = lc_lo[i], lc_hi[i], jt
                    tab_lo[i], tab_n[i] = lc_tab_lo[i], lc_tab_n[i]
                    d0[i] = 0.0
                    dd[i] = 0.0
                lc_lo[i] = -1
            # the geometry at the step's start: the recorded state below only adds the speed
            # and acceleration (s_c may move before then, but only while the lateral change
            # has not started, where the geometry does not depend on it)
            px[i], py[i], ph[i], gwx[i], gwy[i], gbx[i], gby[i] = _geometry(
                pc_s, pc_x, pc_y, pc_h, pc_k, cur[i], s[i], d0[i], dd[i], s_c[i], len_c[i])
            cph[i] = math.cos(ph[i])
            sph[i] = math.sin(ph[i])
        # a uniform grid of the vehicles (a list per cell, in ascending vehicle order)
        gx0, gy0 = px.min() - 1.0, py.min() - 1.0
        nx = int((px.max() - gx0) / _CELL_M) + 1
        ny = int((py.max() - gy0) / _CELL_M) + 1
        n_cells = nx * ny
        if n_cells > len(head):
            head = np.full(n_cells, -1, np.int64)
            cell_seen = np.zeros(n_cells, np.int64)
        for k in range(n - 1, -1, -1):
            c = int((px[k] - gx0) / _CELL_M) * ny + int((py[k] - gy0) / _CELL_M)
            cell_of[k] = c
            nxt[k] = head[c]
            head[c] = k
        for i in range(n):
            ci, si = cph[i], sph[i]
            hi_i = off_hi[i]
            if not started[i]:
                # parked: pull out at go_step once no vehicle approaches in the target lane
                clear = t >= go_step[i]
                if clear:
                    for j in range(n):
                        if j == i:
                            continue
                        dx, dy = _offset_along(px[j] - px[i], py[j] - py[i], ci, si)
                        if -(5.0 + 1.2 * v[j]) < dx < 7.0 and abs(dy + d0[i]) < 2.0 and math.cos(
                                ph[j] - ph[i]) > 0.5:
                            clear = False
                            break
                if not clear:
                    acc[i] = 0.0
                    _record(out, t, i, px[i], py[i], ph[i], gwx[i], gwy[i], gbx[i], gby[i], 0.0,
                            0.0)
                    continue
                started[i] = True
            vi = v[i]
            b = b_comf[i]
            # curvature ahead: speed limits of curves, and how far the path bends
            vd = v_des[i]
            a_curve = FAR
            k_max = 0.0
            k_lo = 0.0 if pc_k[cur[i]] > 0.0 else pc_k[cur[i]]
            k_hi = 0.0 if pc_k[cur[i]] < 0.0 else pc_k[cur[i]]
            horizon = max(_LOOKAHEAD_M, vi * vi / (1.2 * b) + 10.0)
            j = cur[i]
            while j < hi_i and pc_s[j] < s[i] + horizon:
                kab = abs(pc_k[j])
                if pc_s[j] < s[i] + _LOOKAHEAD_M:
                    k_max = max(k_max, kab)
                    k_lo = min(k_lo, pc_k[j])
                    k_hi = max(k_hi, pc_k[j])
                if kab > 1e-6:
                    vl = math.sqrt(a_lat[i] / kab)
                    if j == cur[i]:
                        vd = min(vd, vl)
                    elif vl < vi:
                        ac = (vl * vl - vi * vi) / (2.0 * max(pc_s[j] - s[i], 1.0))
                        a_curve = min(a_curve, ac)
                j += 1
            bend = k_max > 2e-4 or (dd[i] != 0.0 and s[i] + _LOOKAHEAD_M > s_c[i]
                                    and s[i] < s_c[i] + len_c[i])
            gap = FAR
            v_lead = 0.0
            n_cand = 0
            # candidates: the vehicles in the 2 x 2 grid cells nearest to points of the path
            # ahead every _SAMPLE_M (a disc of half a cell around each), each tested once; a cell
            # already visited for this vehicle is skipped (each vehicle is in exactly one cell, so
            # the candidates and their order are those of visiting every cell with a per-vehicle
            # check, at a fraction of the cost: consecutive samples mostly share cells)
            stamp_id += 1
            t0, tn = tab_lo[i], tab_n[i]
            cx_prev, cy_prev = -1, -1
            for q in range(_N_SAMPLES):
                dq = q * _SAMPLE_M
                if bend:
                    sx, sy, _ = _table_xy(tab_x, tab_y, tab_h, t0, tn, s[i] + dq)
                else:
                    sx, sy = px[i] + dq * ci, py[i] + dq * si
                ux = (sx - gx0) / _CELL_M - 0.5
                uy = (sy - gy0) / _CELL_M - 0.5
                cx = int(math.floor(ux))
                cy = int(math.floor(uy))
                if q > 0 and cx == cx_prev and cy == cy_prev:
                    continue  # the same 2 x 2 cells as the previous sample: all visited
                cx_prev, cy_prev = cx, cy
                for ax in range(max(cx, 0), min(cx + 2, nx)):
                    for ay in range(max(cy, 0), min(cy + 2, ny)):
                        c = ax * ny + ay
                        if cell_seen[c] == stamp_id:
                            continue
                        cell_seen[c] = stamp_id
                        mm = head[c]
                        while mm >= 0:
                            cand[n_cand] = mm
                            n_cand += 1
                            mm = nxt[mm]
            for kk in range(n_cand):
                j = cand[kk]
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
                if kind[j] == KIND_CYCLIST and kind[i] != KIND_CYCLIST:
                    lat = 0.5 * (width[i] + width[j]) - 0.05  # pass cyclists closely
                else:
                    lat = 0.5 * (width[i] + width[j]) + 0.35
                if bend:
                    dist = math.sqrt(dxw * dxw + dyw * dyw)
                    if dist > _LOOKAHEAD_M:
                        continue
                    # the path's offset from the tangent at chord x lies in [k_lo, k_hi] x^2 / 2
                    # (small angles; loose when the path turns by more than 0.8 rad)
                    margin = lat + abs(dd[i]) + 0.5
                    if k_max * dist < 0.8:
                        half = 0.5 * dist * dist
                        if dy < k_lo * half * 1.1 - margin or dy > k_hi * half * 1.1 + margin:
                            continue
                    elif abs(dy) > margin + 0.55 * k_max * dist * dist:
                        continue
                    # the path turns by at most k_max * dist before reaching j (the bound's
                    # cosine, cos(k_max dist + 1.4) <= cos(1.4) < 0.2, only when it can decide)
                    # (cos(ph_j - ph_i) from the unit headings first: ~1e-15 from the exact
                    # cosine, so >= 0.2 + 1e-9 decides that the test fails)
                    if k_max * dist < 1.5 and cph[j] * ci + sph[j] * si < 0.2 + _COS_GUARD:
                        cos_ij = math.cos(ph[j] - ph[i])
                        if cos_ij < 0.2 and cos_ij < math.cos(k_max * dist + 1.4):
                            continue
                    if _beside_path(tab_x, tab_y, tab_c, tab_s, tab_dh, t0, tn, s[i] + dist,
                                    d0[i], dd[i], s_c[i], len_c[i], px[j], py[j], lat):
                        continue
                    ahead, dy, hq = _along_path(tab_x, tab_y, tab_h, t0, tn, s[i], d0[i], dd[i],
                                                s_c[i], len_c[i], dist, px[j], py[j])
                    if abs(dy) > lat:
                        continue
                else:
                    if abs(dy) > lat:
                        continue
                    ahead = dx
                    hq = ph[i]
                # a candidate that is not nearer than the leader so far changes nothing: its
                # heading test (a cosine) only for the others
                g = ahead - 0.5 * (length[i] + length[j])
                if not g < gap:
                    continue
                cos_dh = math.cos(ph[j] - hq)
                if cos_dh < 0.3:
                    continue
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
                if bend:
                    dist = math.sqrt(dxw * dxw + dyw * dyw)
                    if abs(dy) > 0.5 * width[i] + 1.3 + abs(dd[i]) + 0.55 * k_max * dist * dist:
                        continue
                    ahead, dy, hq = _along_path(tab_x, tab_y, tab_h, t0, tn, s[i], d0[i], dd[i],
                                                s_c[i], len_c[i], dist, ped_xy[t, p, 0],
                                                ped_xy[t, p, 1])
                else:
                    ahead = dx
                if abs(dy) > 0.5 * width[i] + 0.8:
                    continue
                g = ahead - 0.5 * length[i] - 0.5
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
                    if state == 0 and left_phase[t, road[i]] and oncoming[i] < 0:
                        state = 2  # the leading left-turn phase: only left turns go
                    stop = state == 2
                    if state == 1:
                        need = vi * vi / (2.0 * max(dist, 0.1))
                        if need < _YELLOW_STOP_DECEL:
                            stop = True
                        else:
                            committed[i] = True
                    if stop and dist < gap:
                        gap = max(dist, 0.05)
                        v_lead = 0.0
            # left turns yield to oncoming traffic about to cross
            if (oncoming[i] >= 0 and s[i] < s_turn[i] and not left_phase[t, road[i]]
                    and s_turn[i] - s[i] < 4.0 + 0.5 * length[i] + vi * 1.5):
                for j in range(n):
                    if approach[j] != oncoming[i] or j == i or s_stop[j] < -0.5 * FAR:
                        continue
                    # gap acceptance: an oncoming vehicle in the junction, or one driving on
                    # freely less than 3.5 s from its stop line, is waited for (a creeping queue is
                    # not: drivers turn through its gaps)
                    dist_j = s_stop[j] - s[j]
                    if oncoming[j] < 0 and ((-18.0 < dist_j < 0.0 and v[j] > 1.0)
                                            or (0.0 <= dist_j < 3.5 * v[j] + 3.0 and v[j] > 3.0)):
                        g = s_turn[i] - s[i] - 0.5 * length[i]
                        if g < gap:
                            gap = max(g, 0.05)
                            v_lead = 0.0
                        break
            if dd[i] != 0.0 and d0[i] == 0.0 and s[i] < s_c[i] <= s[i] + vi * dt + 1.0:
                # about to change lanes: wait (move the start) while the target lane is taken
                for j in range(n):
                    if j == i:
                        continue
                    dx, dy = _offset_along(px[j] - px[i], py[j] - py[i], ci, si)
                    if (-(6.0 + 1.5 * v[j]) < dx < 10.0 + vi
                            and abs(dy - dd[i]) < 0.5 * (width[i] + width[j]) + 0.3
                            and math.cos(ph[j] - ph[i]) > 0.5):
                        s_c[i] = s[i] + vi * dt + 1.0
                        break
            am = a_max[i]
            a_des = am * (1.0 - (vi / vd) ** 4)
            if gap < 0.5 * FAR:
                s_star = gap_min[i] + max(0.0, vi * headway[i] + vi * (vi - v_lead)
                                          / (2.0 * math.sqrt(am * b)))
                a_des -= am * (s_star / max(gap, 0.05)) ** 2
            if a_curve < -0.6 * b:  # brake for a curve only when it is time to
                a_des = min(a_des, a_curve)
            bike = kind[i] == KIND_CYCLIST
            a_des = max(-(_B_MAX_CYCLIST if bike else _B_MAX), min(am, a_des))
            a_prev = acc[i]
            if a_des > a_prev:
                a_new = min(a_des, a_prev + _JERK_UP * dt)
            elif bike:
                a_new = max(a_des, a_prev - _JERK_CYCLIST * dt)
            else:
                jerk = _JERK_EMERGENCY if a_des < -b - 1.0 else _JERK_DOWN
                a_new = max(a_des, a_prev - jerk * dt)
            v_new = vi + a_new * dt
            if v_new < 0.0:
                a_new = -vi / dt
                v_new = 0.0
            # the recorded state: pose at the start of the step with the acceleration applied
            # over it (s_c may have moved, but only while the lane change had not started)
            _record(out, t, i, px[i], py[i], ph[i], gwx[i], gwy[i], gbx[i], gby[i], vi, a_new)
            s[i] += vi * dt + 0.5 * a_new * dt * dt
            v[i] = v_new
            acc[i] = a_new
        for k in range(n):
            head[cell_of[k]] = -1
    return out


def _tables(curves: list[Curve]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre-line points and (unwrapped) headings of every curve every ``_TABLE_M``.

    The last, unbounded piece is left out: lookups beyond a table extrapolate straight.
    """
    stations, counts = [], [0]
    for c in curves:
        finite = c.length < 0.5 * FAR
        total = float(c.length[finite].sum()) if finite.any() else 0.0
        stations.append(np.arange(0.0, total + _TABLE_M, _TABLE_M))
        counts.append(len(stations[-1]))
    off = np.cumsum(counts).astype(np.int64)
    # every station a row of its own (no padding to the longest curve)
    s = np.concatenate(stations)[:, None]
    x, y, h = poses_on_curves(curves, np.repeat(np.arange(len(curves)), counts[1:]), s)
    return (np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(y[:, 0]),
            _unwrap_segments(np.ascontiguousarray(h[:, 0]), off), off)


def _unwrap_segments(h: np.ndarray, off: np.ndarray) -> np.ndarray:
    """``np.unwrap`` of every segment ``h[off[q]:off[q + 1]]``, in one pass of its operations.

    The differences across segment boundaries are computed but never used: each segment's
    corrections are summed from its own first difference on (``_segment_cumsum``, numpy's
    sequential cumsum).
    """
    period = 2 * np.pi
    dd = np.diff(h)
    interval_high = period / 2
    interval_low = -interval_high
    ddmod = np.mod(dd - interval_low, period) + interval_low
    np.copyto(ddmod, interval_high, where=(ddmod == interval_low) & (dd > 0))
    ph_correct = ddmod - dd
    np.copyto(ph_correct, 0, where=abs(dd) < interval_high)
    # vals[i]: the correction between h[i - 1] and h[i]; segments [off[q], off[q] + 1) (a
    # segment's first point, not corrected) and [off[q] + 1, off[q + 1])
    vals = np.concatenate([[0.0], ph_correct])
    first = off[:-1]
    bounds = np.sort(np.concatenate([off, first + 1])).astype(np.int64)
    corr = _segment_cumsum(vals, bounds, False)
    up = h.copy()
    rest = np.ones(len(h), bool)
    rest[first] = False
    up[rest] = h[rest] + corr[rest]
    return up


def simulate_vehicles(paths: VehiclePaths, signal: np.ndarray, ped_xy: np.ndarray, dt_s: float,
                      ped_on_road: np.ndarray | None = None,
                      left_phase: np.ndarray | None = None) -> np.ndarray:
    """Runs the traffic simulation.

    Args:
        paths: N vehicles.
        signal: (S, 2) int8 signal state per step and group.
        left_phase: (S, 2) bool: green for left turns only (default: never).
        ped_xy: (S, P, 2) pedestrian map positions per step (obstacles on the road).
        dt_s: step.
        ped_on_road: (S, P) bool: pedestrians that can be in a vehicle's way (default: all).

    Returns:
        (S, N, 7) map-frame ``x, y, heading, vx, vy, ax, ay`` per step.
    """
    steps = len(signal)
    if len(paths) == 0:
        return np.zeros((steps, 0, 7))
    pc_s, pc_x, pc_y, pc_h, pc_k, _, off = flatten(paths.curves)
    lo, hi = off[paths.curve], off[paths.curve + 1]
    tab_x, tab_y, tab_h, tab_off = _tables(paths.curves)
    # lane changes may start later than planned (gap acceptance moves s_c forward; poses before
    # the start do not depend on s_c, so the recorded states stay exact)
    s_c = paths.s_c.astype(float).copy()
    has_lc = paths.lc_curve >= 0
    lc = np.where(has_lc, paths.lc_curve, 0)
    t_lo, t_hi = tab_off[paths.curve], tab_off[paths.curve + 1]
    return _simulate_vehicles(
        pc_s, pc_x, pc_y, pc_h, pc_k, lo.copy(), hi.copy(), tab_x, tab_y, tab_h, t_lo.copy(),
        t_hi - t_lo, np.where(has_lc, off[lc], -1), np.where(has_lc, off[lc + 1], -1),
        lo + paths.lc_first, tab_off[lc], tab_off[lc + 1] - tab_off[lc],
        paths.d0.astype(float).copy(), paths.dd.astype(float).copy(), s_c, paths.len_c,
        paths.s_init, paths.v_init, paths.v_des, paths.a_lat, paths.a_max, paths.b_comf,
        paths.headway_s, paths.gap_min_m, paths.s_stop, paths.road, paths.approach,
        paths.oncoming, paths.s_turn, paths.go_step, paths.length, paths.width, paths.kind,
        signal, np.zeros(signal.shape, np.bool_) if left_phase is None else
        np.ascontiguousarray(left_phase, np.bool_), np.ascontiguousarray(ped_xy, np.float64),
        np.ones(ped_xy.shape[:2], np.bool_) if ped_on_road is None else
        np.ascontiguousarray(ped_on_road, np.bool_), dt_s, steps)


@numba.njit(cache=True)
def _simulate_walkers(pc_s: np.ndarray, pc_x: np.ndarray, pc_y: np.ndarray, pc_h: np.ndarray,
                      pc_k: np.ndarray, pc_flag: np.ndarray, off_lo: np.ndarray,
                      off_hi: np.ndarray, d0: np.ndarray, stop_s: np.ndarray,
                      dwell: np.ndarray, wait_group: np.ndarray, cross_m: np.ndarray,
                      v_des: np.ndarray, speed_factor: np.ndarray, a_up: np.ndarray,
                      b_down: np.ndarray, green_left: np.ndarray, dt: float, steps: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    n = len(v_des)
    out = np.empty((steps, n, 7))
    on_road = np.zeros((steps, n), np.bool_)
    n_stops = stop_s.shape[1]
    for i in range(n):
        s = 0.0
        v = 0.0
        a = 0.0
        k = 0  # the stop the pedestrian is at (waiting) or heading for (moving)
        waiting = True
        timer = dwell[i, 0]
        j = off_lo[i]
        for t in range(steps):
            if waiting:
                a_new = 0.0
                timer -= dt
                if timer <= 0.0 and k + 1 < n_stops and stop_s[i, k + 1] < 0.5 * FAR:
                    g = wait_group[i, k]
                    if g < 0 or green_left[t, 1 - g] >= cross_m[i, k] / v_des[i] + 2.0:
                        waiting = False
                        k += 1
            if not waiting:
                rem = stop_s[i, k] - s
                v_cmd = v_des[i] * speed_factor[t, i]
                v_brake = math.sqrt(2.0 * b_down[i] * max(rem - 0.02, 0.0))
                if v_brake < v_cmd:
                    v_cmd = v_brake
                a_des = max(-1.5, min(a_up[i], (v_cmd - v) / _PED_TAU_S))
                a_new = max(a - _PED_JERK * dt, min(a + _PED_JERK * dt, a_des))
                if rem < 0.3 and v < 0.05:
                    a_new = -v / dt  # the last few centimetres: stop exactly at the stop
                if v + a_new * dt < 0.0:
                    a_new = -v / dt
            j = _find(pc_s, off_lo[i], off_hi[i], j, s)
            r = pose(pc_s, pc_x, pc_y, pc_h, pc_k, j, s, d0[i], 0.0, 0.0, 1.0, v, a_new)
            for q in range(7):
                out[t, i, q] = r[q]
            on_road[t, i] = pc_flag[j] != 0
            s += v * dt + 0.5 * a_new * dt * dt
            v += a_new * dt
            a = a_new
            if not waiting and v <= 0.0:
                v = 0.0
                a = 0.0
                if stop_s[i, k] - s < 0.3:
                    waiting = True
                    timer = dwell[i, k]
    return out, on_road


def simulate_walkers(walkers: Walkers, green_left: np.ndarray, dt_s: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Runs the pedestrians.

    Args:
        walkers: P pedestrians.
        green_left: (S, 2) remaining green seconds per step and signal group.
        dt_s: step.

    Returns:
        (S, P, 7) map-frame ``x, y, heading, vx, vy, ax, ay`` per step, and (S, P) bool: on a
        roadway (crossing).
    """
    steps = len(green_left)
    if len(walkers) == 0:
        return np.zeros((steps, 0, 7)), np.zeros((steps, 0), bool)
    pc_s, pc_x, pc_y, pc_h, pc_k, pc_flag, off = flatten(walkers.curves)
    lo, hi = off[walkers.curve], off[walkers.curve + 1]
    return _simulate_walkers(pc_s, pc_x, pc_y, pc_h, pc_k, pc_flag, lo, hi, walkers.d0,
                             walkers.stop_s, walkers.dwell_s, walkers.wait_group,
                             walkers.cross_m, walkers.v_des,
                             np.ascontiguousarray(walkers.speed_factor[:steps], np.float64),
                             walkers.a_up, walkers.b_down,
                             np.ascontiguousarray(green_left, np.float64), dt_s, steps)
