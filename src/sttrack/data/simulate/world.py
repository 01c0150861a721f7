"""The procedural road map of a simulated segment and the initial placement of its agents.

Map frame (metres): the ego's road ("main", road 0) runs along x with its centre line at y = 0;
the crossing road (road 1) runs along y with its centre line at x = 0, so the intersection is at
the origin. Each road has ``lanes`` driving lanes per direction (right-hand traffic), a parking
lane along both curbs and sidewalks beyond them. Crosswalks continue each road's sidewalks across
the other road; stop lines sit 1 m before the crosswalks. Signals alternate green / yellow /
all-red between the two roads.

An *approach* ``a`` is a direction of travel: 0 east (road 0), 1 north (road 1), 2 west (road 0),
3 south (road 1). In the approach frame a point is ``C + u * d + y * n`` with ``d`` the direction
of travel, ``n`` its left normal, ``u`` the "along" coordinate (negative before the intersection)
and ``y`` the lateral offset (lane ``i``, 0 innermost, has ``y = -(i + 0.5) * lane_width``).

Vehicle paths (:class:`VehiclePaths`) are a straight piece, an optional circular arc (a turn at
the intersection) and a straight exit, plus a smooth lateral offset ``d(s)`` on the first piece
(lane changes, pulling out of a parking spot). Because agents move by arc length ``s(t)`` along
such paths, velocities and accelerations are exact derivatives:
``v = s' (T + d_s N)``, ``a = s'' (T + d_s N) + s'^2 (d_ss N + kappa T_perp)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sttrack.data.simulate.config import SimConfig

FAR = 1.0e9
"""Length of the unbounded straight pieces of paths (and 'no stop line' marker)."""

KIND_CAR, KIND_CYCLIST = 0, 1


@dataclasses.dataclass(frozen=True)
class RoadMap:
    """Geometry and signal timing of one segment's roads.

    Attributes:
        lanes: (2,) driving lanes per direction of road 0 and road 1.
        lane_width_m: lane width.
        half_width_m: (2,) centre line to outer lane edge.
        curb_m: (2,) centre line to curb (outer edge of the parking lane).
        sidewalk_m: sidewalk width.
        cycle_s: signal cycle length.
        green_s: (2,) green time per road; yellow and all-red follow each green.
        yellow_s: yellow time.
        all_red_s: all-red time.
        offset_s: time into the cycle at t = 0 of the simulation (start of burn-in).
    """

    lanes: np.ndarray
    lane_width_m: float
    half_width_m: np.ndarray
    curb_m: np.ndarray
    sidewalk_m: float
    cycle_s: float
    green_s: np.ndarray
    yellow_s: float
    all_red_s: float
    offset_s: float

    def approach_axes(self, approach: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Heading, direction ``d`` and left normal ``n`` of approaches.

        Args:
            approach: (N,) approach indices 0..3.

        Returns:
            (N,) heading, (N, 2) d, (N, 2) n.
        """
        heading = np.asarray(approach) * (np.pi / 2)
        d = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
        return heading, np.round(d, 12), np.round(n, 12)

    def stop_along(self, approach: np.ndarray) -> np.ndarray:
        """(N,) along coordinate of the stop line of each approach."""
        other = 1 - np.asarray(approach) % 2
        return -(self.curb_m[other] + self.sidewalk_m + 1.0)

    def signal_states(self, steps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Signal state and remaining green time per step and road.

        Returns:
            (steps, 2) int8 states (0 green, 1 yellow, 2 red) and (steps, 2) float remaining green
            seconds (0 when not green).
        """
        t = (np.arange(steps) * dt_s + self.offset_s) % self.cycle_s
        g0, g1 = self.green_s
        y, ar = self.yellow_s, self.all_red_s
        start = np.array([0.0, g0 + y + ar])  # phase start of each road's green
        tau = (t[:, None] - start[None, :]) % self.cycle_s
        green = tau < np.array([g0, g1])
        yellow = ~green & (tau < np.array([g0, g1]) + y)
        state = np.where(green, 0, np.where(yellow, 1, 2)).astype(np.int8)
        remaining = np.where(green, np.array([g0, g1]) - tau, 0.0)
        return state, remaining


def build_road_map(rng: np.random.Generator, config: SimConfig, total_s: float) -> RoadMap:
    """Draws one segment's road map and signal timing."""
    lanes = np.array([config.lanes_main, rng.choice(np.array(config.lanes_cross_choices))])
    half = lanes * config.lane_width_m
    curb = half + config.parking_width_m
    green = rng.uniform(*config.green_s, size=2)
    cycle = float(green.sum() + 2 * (config.yellow_s + config.all_red_s))
    return RoadMap(
        lanes=lanes,
        lane_width_m=config.lane_width_m,
        half_width_m=half.astype(float),
        curb_m=curb.astype(float),
        sidewalk_m=config.sidewalk_width_m,
        cycle_s=cycle,
        green_s=green,
        yellow_s=config.yellow_s,
        all_red_s=config.all_red_s,
        offset_s=float(rng.uniform(0.0, cycle)),
    )


@dataclasses.dataclass
class VehiclePaths:
    """Struct-of-arrays description of N vehicles (or cyclists) moving along paths.

    Attributes:
        p0: (N, 2) map position of ``s = 0`` (before the lateral offset).
        h0: (N,) heading of the first straight piece.
        len0: (N,) length of the first straight piece (``FAR`` for straight paths).
        kappa: (N,) signed curvature of the arc (0: none).
        len1: (N,) arc length.
        d0: (N,) lateral offset at the start (left positive).
        dd: (N,) total lateral offset change of the lane change / pull-out.
        s_c: (N,) arc length where the lateral change starts.
        len_c: (N,) length over which it happens.
        s_init: (N,) initial arc length.
        v_init: (N,) initial speed.
        v_des: (N,) desired speed.
        v_turn: (N,) speed limit on the arc.
        a_max: (N,) maximum acceleration.
        b_comf: (N,) comfortable deceleration.
        headway_s: (N,) desired time headway.
        gap_min_m: (N,) minimum standstill gap.
        s_stop: (N,) arc length of the stop line (``-FAR``: none ahead).
        road: (N,) road whose signal applies.
        approach: (N,) approach index (for left-turn yielding).
        go_step: (N,) step before which the vehicle stays parked (pull-outs).
        length: (N,) box length. width: (N,) box width. height: (N,) box height.
        kind: (N,) ``KIND_CAR`` or ``KIND_CYCLIST``.
    """

    p0: np.ndarray
    h0: np.ndarray
    len0: np.ndarray
    kappa: np.ndarray
    len1: np.ndarray
    d0: np.ndarray
    dd: np.ndarray
    s_c: np.ndarray
    len_c: np.ndarray
    s_init: np.ndarray
    v_init: np.ndarray
    v_des: np.ndarray
    v_turn: np.ndarray
    a_max: np.ndarray
    b_comf: np.ndarray
    headway_s: np.ndarray
    gap_min_m: np.ndarray
    s_stop: np.ndarray
    road: np.ndarray
    approach: np.ndarray
    go_step: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return len(self.h0)

    @staticmethod
    def concat(parts: list[VehiclePaths]) -> VehiclePaths:
        """Concatenates path sets."""
        return VehiclePaths(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                               for f in dataclasses.fields(VehiclePaths)})


@dataclasses.dataclass
class StaticObjects:
    """Objects that never move (parked vehicles, pedestrians standing are handled as walkers).

    Attributes:
        xy: (N, 2) map positions. heading: (N,). length, width, height: (N,).
    """

    xy: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray

    def __len__(self) -> int:
        return len(self.heading)


@dataclasses.dataclass
class Walkers:
    """Pedestrians following polylines of waypoints, stopping at each (see ``agents.simulate_walkers``).

    Attributes:
        waypoints: (P, K, 2) map positions. num_waypoints: (P,) used waypoints (1: standing).
        dwell_s: (P, K) wait at each waypoint before leaving it.
        wait_road: (P, K) road crossed on the leg leaving each waypoint, whose walk signal the
            pedestrian waits for (-1: none).
        v_des: (P,). heading0: (P,) heading while standing.
        length, width, height: (P,) box sizes.
    """

    waypoints: np.ndarray
    num_waypoints: np.ndarray
    dwell_s: np.ndarray
    wait_road: np.ndarray
    v_des: np.ndarray
    heading0: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray

    def __len__(self) -> int:
        return len(self.v_des)


def vehicle_sizes(rng: np.random.Generator, n: int, long_prob: float) -> tuple[np.ndarray, ...]:
    """Draws (length, width, height) of n vehicles: cars, SUVs/vans and a few trucks/buses."""
    u = rng.uniform(size=n)
    long_ = u < long_prob
    suv = ~long_ & (u < long_prob + 0.3)
    length = np.where(long_, rng.uniform(7.5, 12.5, n),
                      np.where(suv, rng.uniform(4.7, 5.6, n), rng.uniform(4.1, 4.9, n)))
    width = np.where(long_, rng.uniform(2.4, 2.6, n),
                     np.where(suv, rng.uniform(1.9, 2.1, n), rng.uniform(1.75, 1.95, n)))
    height = np.where(long_, rng.uniform(2.9, 3.6, n),
                      np.where(suv, rng.uniform(1.7, 2.1, n), rng.uniform(1.4, 1.65, n)))
    return length, width, height


def _lane_y(lane: np.ndarray, w: float) -> np.ndarray:
    return -(np.asarray(lane) + 0.5) * w


def _fill_positions(rng: np.random.Generator, lo: float, hi: float, spacing: float,
                    exclude: tuple[float, float]) -> np.ndarray:
    """Along positions of vehicles in one lane between lo and hi, skipping an interval."""
    n_max = int((hi - lo) / 6.0) + 2
    gaps = 6.0 + rng.gamma(2.0, max(spacing - 6.0, 1.0) / 2.0, size=n_max)
    u = lo + rng.uniform(0, spacing) + np.cumsum(gaps) - gaps[0]
    u = u[u < hi]
    return u[(u < exclude[0]) | (u > exclude[1])]


def moving_vehicles(rng: np.random.Generator, config: SimConfig, roads: RoadMap,
                    regions: np.ndarray) -> VehiclePaths:
    """Lane-following vehicles on every approach, with turns and lane changes.

    Args:
        rng: random stream.
        config: world configuration.
        roads: road map.
        regions: (4, 2) along-coordinate interval to fill, per approach.
    """
    spacing = rng.uniform(*config.moving_spacing_m)
    appr_l, lane_l, u_l = [], [], []
    for a in range(4):
        road = a % 2
        box = (float(roads.stop_along(np.array([a]))[0]) - 4.0, float(roads.curb_m[1 - road]) + 4.0)
        for lane_index in range(int(roads.lanes[road])):
            u = _fill_positions(rng, regions[a, 0], regions[a, 1], spacing, box)
            appr_l.append(np.full(len(u), a))
            lane_l.append(np.full(len(u), lane_index))
            u_l.append(u)
    approach = np.concatenate(appr_l).astype(np.int64)
    lanes = np.concatenate(lane_l).astype(np.int64)
    u0 = np.concatenate(u_l)
    paths = _vehicle_paths(rng, config, roads, approach, lanes, u0, kind=KIND_CAR)
    # drop vehicles that would overlap their predecessor in the lane (long vehicles)
    order = np.lexsort((u0, lanes, approach))
    keep = np.ones(len(u0), bool)
    prev = -1
    for k in order:
        if prev >= 0 and approach[prev] == approach[k] and lanes[prev] == lanes[k] and (
                u0[k] - u0[prev] < 0.5 * (paths.length[k] + paths.length[prev]) + 2.0):
            keep[k] = False
            continue
        prev = k
    return VehiclePaths(**{k: v[keep] for k, v in vars(paths).items()})


def _vehicle_paths(rng: np.random.Generator, config: SimConfig, roads: RoadMap,
                   approach: np.ndarray, lane: np.ndarray, u0: np.ndarray, kind: int,
                   maneuver: np.ndarray | None = None, lateral: np.ndarray | None = None
                   ) -> VehiclePaths:
    """Builds paths for vehicles at along ``u0`` in ``lane`` of ``approach``.

    Args:
        rng: random stream.
        config: world configuration.
        roads: road map.
        approach: (N,) approach indices.
        lane: (N,) lane indices (0 innermost).
        u0: (N,) initial along coordinates.
        kind: ``KIND_CAR`` or ``KIND_CYCLIST``.
        maneuver: (N,) 0 straight, 1 right, 2 left (drawn when None).
        lateral: (N,) extra constant lateral offset (cyclists ride near the curb).
    """
    n = len(u0)
    w = roads.lane_width_m
    road = approach % 2
    nl = roads.lanes[road]
    heading, d, nrm = roads.approach_axes(approach)
    u_stop = roads.stop_along(approach)
    before = u0 < u_stop - 3.0
    if maneuver is None:
        r = rng.uniform(size=n)
        p_right, p_left = config.turn_probs
        maneuver = np.where(r < p_right, 1, np.where(r < p_right + p_left, 2, 0))
        # right turns from the rightmost lane, left turns from the leftmost one
        maneuver = np.where((maneuver == 1) & (lane != nl - 1), 0, maneuver)
        maneuver = np.where((maneuver == 2) & (lane != 0), 0, maneuver)
    maneuver = np.where(before, maneuver, 0)
    y_in = _lane_y(lane, w)
    exit_road = 1 - road
    exit_lanes = roads.lanes[exit_road]
    curb_own = roads.curb_m[road]
    radius = np.where(maneuver == 1, np.maximum(3.5, curb_own - np.abs(y_in) + 1.0),
                      curb_own + np.abs(y_in))
    i_out = np.where(maneuver == 1, exit_lanes - 1, 0)
    along_arc = np.where(maneuver == 1, -(i_out + 0.5) * w - radius, (i_out + 0.5) * w - radius)
    turning = (maneuver > 0) & (along_arc > u0 + 1.0)
    maneuver = np.where(turning, maneuver, 0)
    len0 = np.where(turning, along_arc - u0, FAR)
    kappa = np.where(maneuver == 1, -1.0 / radius, np.where(maneuver == 2, 1.0 / radius, 0.0))
    len1 = np.where(turning, radius * np.pi / 2, 0.0)
    extra = np.zeros(n) if lateral is None else lateral
    p0 = d * u0[:, None] + nrm * (y_in + extra)[:, None]
    # lane changes: straight vehicles well before or after the intersection
    dd = np.zeros(n)
    s_c = np.zeros(n)
    len_c = np.ones(n)
    if kind == KIND_CAR:
        lc = (maneuver == 0) & (rng.uniform(size=n) < config.lane_change_prob) & (nl > 1)
        target = np.where(lane == 0, 1, np.where(lane == nl - 1, lane - 1,
                                                 lane + rng.choice([-1, 1], size=n)))
        dd = np.where(lc, _lane_y(target, w) - y_in, 0.0)
        len_c = rng.uniform(35.0, 60.0, n)
        s_c = rng.uniform(5.0, 120.0, n)
        # keep the manoeuvre out of the intersection box
        u_start, u_end = u0 + s_c, u0 + s_c + len_c
        box_lo, box_hi = u_stop - 15.0, roads.curb_m[1 - road] + 5.0
        clash = (u_end > box_lo) & (u_start < box_hi)
        dd = np.where(clash, 0.0, dd)
    length, width, height = vehicle_sizes(rng, n, config.long_vehicle_prob)
    if kind == KIND_CYCLIST:
        length = rng.uniform(1.6, 1.9, n)
        width = rng.uniform(0.55, 0.8, n)
        height = rng.uniform(1.6, 1.85, n)
        v_des = rng.uniform(3.5, 7.0, n)
        a_max = rng.uniform(0.6, 1.0, n)
    else:
        v_des = rng.uniform(*config.vehicle_speed_mps, size=n) * np.where(length > 7, 0.85, 1.0)
        a_max = rng.uniform(1.2, 2.0, n) * np.where(length > 7, 0.6, 1.0)
    v_turn = np.sqrt(rng.uniform(1.8, 2.8, n) * np.where(turning, radius, FAR))
    s_stop = np.where(before, u_stop - u0, -FAR)
    return VehiclePaths(
        p0=p0, h0=heading, len0=len0, kappa=kappa, len1=len1,
        d0=np.zeros(n), dd=dd, s_c=s_c, len_c=len_c,
        s_init=np.zeros(n), v_init=v_des * rng.uniform(0.5, 1.0, n), v_des=v_des, v_turn=v_turn,
        a_max=a_max, b_comf=rng.uniform(1.5, 2.5, n), headway_s=rng.uniform(1.0, 1.8, n),
        gap_min_m=rng.uniform(1.5, 3.0, n), s_stop=s_stop, road=road.astype(np.int64),
        approach=approach.astype(np.int64), go_step=np.zeros(n, np.int64),
        length=length, width=width, height=height, kind=np.full(n, kind, np.int64),
    )


def ego_path(rng: np.random.Generator, config: SimConfig, roads: RoadMap, u0: float) -> VehiclePaths:
    """The ego: eastbound on the main road, possibly turning at the intersection."""
    lanes = int(roads.lanes[0])
    r = rng.uniform()
    maneuver = 0
    if r < config.ego_turn_prob:
        maneuver = 1 if rng.uniform() < 0.5 else 2
    lane = lanes - 1 if maneuver == 1 else (0 if maneuver == 2 else int(rng.integers(lanes)))
    path = _vehicle_paths(rng, config, roads, np.array([0]), np.array([lane]), np.array([u0]),
                          kind=KIND_CAR, maneuver=np.array([maneuver]))
    path.dd[:] = 0.0
    path.v_des[:] = rng.uniform(*config.ego_speed_mps)
    path.length[:], path.width[:], path.height[:] = 4.9, 1.95, 1.75
    return path


def cyclists(rng: np.random.Generator, config: SimConfig, roads: RoadMap,
             regions: np.ndarray) -> VehiclePaths:
    """Cyclists riding near the curb in the rightmost lane, going straight."""
    n = int(rng.integers(config.cyclists[0], config.cyclists[1] + 1))
    approach = rng.choice(np.array([0, 0, 2, 2, 1, 3]), size=n)
    lo, hi = regions[approach, 0], regions[approach, 1]
    u0 = rng.uniform(lo, lo + 0.6 * (hi - lo))
    u_stop = roads.stop_along(approach)
    u0 = np.where(np.abs(u0 - u_stop) < 25, u_stop - 25.0 - rng.uniform(0, 30, n), u0)
    lane = roads.lanes[approach % 2] - 1
    lateral = -np.full(n, 0.5 * roads.lane_width_m - 0.3)  # right edge of the lane
    return _vehicle_paths(rng, config, roads, approach, lane, u0, kind=KIND_CYCLIST,
                          maneuver=np.zeros(n, np.int64), lateral=lateral)


def parked_vehicles(rng: np.random.Generator, config: SimConfig, roads: RoadMap,
                    x_range: tuple[float, float], y_range: tuple[float, float],
                    lot_x_range: tuple[float, float]) -> StaticObjects:
    """Vehicles parked along every curb (and in parking lots beside the main road)."""
    occupancy = rng.uniform(*config.parking_occupancy)
    xs, hs, ls, ws, hts = [], [], [], [], []
    for road in (0, 1):
        lo, hi = (x_range if road == 0 else y_range)
        clear = roads.curb_m[1 - road] + roads.sidewalk_m + 6.0  # no parking near the junction
        lat = roads.half_width_m[road] + 0.5 * config.parking_width_m
        for side in (-1.0, 1.0):
            n_max = int((hi - lo) / 4.0) + 2
            length, width, height = vehicle_sizes(rng, n_max, config.long_vehicle_prob * 0.5)
            spot = length + rng.uniform(0.8, 2.8, n_max)
            along = lo + np.cumsum(spot) - spot / 2
            keep = (along < hi) & (np.abs(along) > clear) & (rng.uniform(size=n_max) < occupancy)
            # driveways: short gaps without cars
            keep &= np.sin(along / rng.uniform(25, 60) + rng.uniform(0, 6.3)) < 0.85
            k = int(keep.sum())
            along = along[keep]
            lat_k = side * (lat + rng.normal(0, 0.15, k))
            # park in the direction of the adjacent traffic (right-hand traffic), mostly
            forward = (side < 0) == (rng.uniform(size=k) < 0.95)
            base = 0.0 if road == 0 else np.pi / 2
            heading = base + np.where(forward, 0.0, np.pi) + rng.normal(0, 0.03, k)
            xy = np.stack([along, lat_k], 1) if road == 0 else np.stack([lat_k, along], 1)
            xs.append(xy)
            hs.append(heading)
            ls.append(length[keep])
            ws.append(width[keep])
            hts.append(height[keep])
    # parking lots beside the main road, behind the sidewalk
    for side in (-1.0, 1.0):
        if rng.uniform() >= config.parking_lot_prob:
            continue
        x_lo = rng.uniform(*lot_x_range)
        x_len = rng.uniform(30.0, 80.0)
        depth_rows = int(rng.integers(1, 4))
        y0 = roads.curb_m[0] + roads.sidewalk_m + rng.uniform(2.0, 6.0)
        occ = rng.uniform(0.3, 0.8)
        for row in range(depth_rows):
            n_st = int(x_len / 2.7)
            stall_x = x_lo + 1.35 + 2.7 * np.arange(n_st)
            for half in (0, 1):
                y = y0 + row * 18.0 + half * 5.6 + 2.8
                keep = (rng.uniform(size=n_st) < occ) & (np.abs(stall_x) > roads.curb_m[1] + 8)
                k = int(keep.sum())
                length, width, height = vehicle_sizes(rng, k, 0.0)
                xs.append(np.stack([stall_x[keep] + rng.normal(0, 0.1, k),
                                    side * (y + rng.normal(0, 0.2, k))], 1))
                face = rng.uniform(size=k) < 0.5
                hs.append(np.where(face, np.pi / 2, -np.pi / 2) + rng.normal(0, 0.05, k))
                ls.append(length)
                ws.append(width)
                hts.append(height)
    return StaticObjects(xy=np.concatenate(xs).reshape(-1, 2), heading=np.concatenate(hs),
                         length=np.concatenate(ls), width=np.concatenate(ws),
                         height=np.concatenate(hts))


def pullouts(rng: np.random.Generator, config: SimConfig, roads: RoadMap, parked: StaticObjects,
             x_window: tuple[float, float], burn_steps: int, steps: int
             ) -> tuple[VehiclePaths, np.ndarray]:
    """Turns a few parked cars on the main road into vehicles that pull out into traffic.

    Returns:
        The pull-out vehicles and the indices of the parked vehicles they replace.
    """
    lat = roads.half_width_m[0] + 0.5 * config.parking_width_m
    x, y = parked.xy[:, 0], parked.xy[:, 1]
    forward_east = (np.abs(y + lat) < 0.6) & (np.cos(parked.heading) > 0.9)
    forward_west = (np.abs(y - lat) < 0.6) & (np.cos(parked.heading) < -0.9)
    ok = (forward_east | forward_west) & (x > x_window[0]) & (x < x_window[1]) & (parked.length < 7)
    # room to steer out: no parked vehicle within 7 m ahead in the same parking lane
    direction = np.where(forward_east, 1.0, -1.0)
    ahead = direction[:, None] * (x[None, :] - x[:, None])
    bumper = ahead - 0.5 * (parked.length[:, None] + parked.length[None, :])
    same_lane = np.abs(y[None, :] - y[:, None]) < 1.2
    blocked = (same_lane & (ahead > 0) & (bumper < 7.0)).any(axis=1)
    cand = np.flatnonzero(ok & ~blocked)
    k = min(len(cand), int(rng.integers(config.pullouts[0], config.pullouts[1] + 1)))
    if k == 0:
        return _empty_paths(), np.zeros(0, np.int64)
    idx = np.sort(rng.choice(cand, size=k, replace=False))
    approach = np.where(forward_east[idx], 0, 2)
    u0 = np.where(approach == 0, x[idx], -x[idx])
    lane = np.full(k, int(roads.lanes[0]) - 1)
    paths = _vehicle_paths(rng, config, roads, approach, lane, u0, kind=KIND_CAR,
                           maneuver=np.zeros(k, np.int64))
    y_lane = _lane_y(lane, roads.lane_width_m)
    paths.d0[:] = -lat - y_lane  # lateral offset of the parking spot from the lane centre
    paths.dd[:] = -paths.d0
    paths.s_c[:] = 0.5
    paths.len_c[:] = rng.uniform(8.0, 11.0, k)
    paths.v_init[:] = 0.0
    paths.length[:], paths.width[:], paths.height[:] = (parked.length[idx], parked.width[idx],
                                                        parked.height[idx])
    paths.go_step[:] = burn_steps + rng.integers(0, max(1, int(0.7 * steps)), k)
    return paths, idx


def _empty_paths() -> VehiclePaths:
    z = np.zeros(0)
    zi = np.zeros(0, np.int64)
    return VehiclePaths(p0=np.zeros((0, 2)), h0=z, len0=z, kappa=z, len1=z, d0=z, dd=z, s_c=z,
                        len_c=z, s_init=z, v_init=z, v_des=z, v_turn=z, a_max=z, b_comf=z,
                        headway_s=z, gap_min_m=z, s_stop=z, road=zi, approach=zi, go_step=zi,
                        length=z, width=z, height=z, kind=zi)


def walkers(rng: np.random.Generator, config: SimConfig, roads: RoadMap,
            x_range: tuple[float, float], y_range: tuple[float, float]) -> Walkers:
    """Pedestrians on the sidewalks: standing, walking (with stops), crossing, jaywalking; some in groups."""
    sw = roads.sidewalk_m
    density = rng.uniform(*config.pedestrians_per_100m) / 100.0
    k_max = 4
    wps, nwp, dwell, wait, vdes, head0 = [], [], [], [], [], []
    for road in (0, 1):
        lo, hi = (x_range if road == 0 else y_range)
        for side in (-1.0, 1.0):
            n = int(rng.poisson(density * (hi - lo)))
            along = rng.uniform(lo, hi, n)
            v = rng.uniform(0.9, 1.7, n)
            direction = rng.choice([-1.0, 1.0], size=n)
            standing = rng.uniform(size=n) < config.standing_frac
            # sidewalk "lanes": standing people near the curb or the buildings, walkers keep
            # to one half by direction (so that they rarely walk through each other)
            u_lane = rng.uniform(size=n)
            walk_off = np.where(direction * side > 0, 0.3 + 0.2 * u_lane, 0.5 + 0.2 * u_lane)
            stand_off = np.where(u_lane < 0.5, 0.05 + 0.1 * u_lane, 0.85 + 0.1 * u_lane)
            lat = side * (roads.curb_m[road] + sw * np.where(standing, stand_off, walk_off))
            r = rng.uniform(size=n)
            crossing = ~standing & (r < config.crossing_frac)
            jaywalk = ~standing & ~crossing & (r < config.crossing_frac + config.jaywalk_frac)
            # crossing pedestrians walk toward the junction from within 60 m of it
            along = np.where(crossing, -direction * rng.uniform(roads.curb_m[1 - road] + 2, 60, n),
                             along)
            p = np.zeros((n, k_max, 2))
            cnt = np.ones(n, np.int64)
            dw = np.zeros((n, k_max))
            wr = np.full((n, k_max), -1, np.int64)
            walk_len = v * (config.frames * config.dt_s + 20.0)
            # plain walkers: two legs with a stop in the middle sometimes
            mid = along + direction * walk_len * rng.uniform(0.2, 0.8, n)
            end = along + direction * walk_len
            a_pts = np.stack([along, mid, end], 1)
            dw_mid = np.where(rng.uniform(size=n) < 0.35, rng.uniform(1.0, 8.0, n), 0.0)
            # crossing: to the curb of the crossed road, across, then on
            curb_o = roads.curb_m[1 - road]
            # they wait spread over the sidewalk and up to 3 m back from the curb
            lat = np.where(crossing, side * (roads.curb_m[road] + sw * rng.uniform(0.1, 0.9, n)), lat)
            c_pts = np.stack([along, -direction * (curb_o + rng.uniform(0.2, 3.0, n)),
                              direction * curb_o,
                              direction * (curb_o + walk_len)], 1)
            for j in range(n):
                if standing[j]:
                    p[j, 0] = _road_point(road, along[j], lat[j])
                elif crossing[j]:
                    for q in range(4):
                        p[j, q] = _road_point(road, c_pts[j, q], lat[j])
                    cnt[j] = 4
                    wr[j, 1] = 1 - road
                    dw[j, 1] = 0.5
                elif jaywalk[j]:
                    far = -np.sign(lat[j]) * (roads.curb_m[road] + 1.0)
                    cross_at = along[j] + direction[j] * rng.uniform(3, 20)
                    p[j, 0] = _road_point(road, along[j], lat[j])
                    p[j, 1] = _road_point(road, cross_at, np.sign(lat[j]) * (roads.curb_m[road] - 0.3))
                    p[j, 2] = _road_point(road, cross_at, far)
                    p[j, 3] = _road_point(road, cross_at + direction[j] * walk_len[j], far
                                          + np.sign(far) * 1.0)
                    cnt[j] = 4
                    dw[j, 1] = rng.uniform(0.5, 4.0)
                else:
                    for q in range(3):
                        p[j, q] = _road_point(road, a_pts[j, q], lat[j])
                    cnt[j] = 3
                    dw[j, 1] = dw_mid[j]
            dw[:, 0] = np.where(standing, 0.0, rng.exponential(2.0, n))
            heading = rng.uniform(-np.pi, np.pi, n)
            wps.append(p)
            nwp.append(cnt)
            dwell.append(dw)
            wait.append(wr)
            vdes.append(v)
            head0.append(heading)
    wp = np.concatenate(wps)
    nw = np.concatenate(nwp)
    dwl = np.concatenate(dwell)
    wt = np.concatenate(wait)
    vd = np.concatenate(vdes)
    h0 = np.concatenate(head0)
    # groups: copies walking side by side (same timing, shifted by ~0.7 m)
    g = np.flatnonzero(rng.uniform(size=len(vd)) < config.group_prob)
    if len(g):
        offset = rng.normal(0, 0.5, (len(g), 2))
        offset += 1.0 * offset / np.maximum(np.linalg.norm(offset, axis=1, keepdims=True), 1e-6)
        wp = np.concatenate([wp, wp[g] + offset[:, None, :]])
        nw = np.concatenate([nw, nw[g]])
        dwl = np.concatenate([dwl, dwl[g]])
        wt = np.concatenate([wt, wt[g]])
        vd = np.concatenate([vd, vd[g]])
        h0 = np.concatenate([h0, h0[g] + rng.normal(0, 0.3, len(g))])
    m = len(vd)
    return Walkers(waypoints=wp, num_waypoints=nw, dwell_s=dwl, wait_road=wt, v_des=vd,
                   heading0=h0, length=rng.uniform(0.45, 1.0, m), width=rng.uniform(0.45, 0.9, m),
                   height=rng.uniform(1.5, 1.92, m))


def _road_point(road: int, along: float, lateral: float) -> tuple[float, float]:
    return (along, lateral) if road == 0 else (lateral, along)
