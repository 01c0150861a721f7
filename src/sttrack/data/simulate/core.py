"""Simulated WOD-like segments: world, traffic, sensor and detector put together (DESIGN §6).

A segment is simulated in the map frame of :mod:`~sttrack.data.simulate.world` for a burn-in of
``BURN_IN_S`` seconds (so queues at the signal and gaps in traffic are already realistic at the
first frame) plus ``config.frames`` recorded frames. Poses place the map at a random position and
orientation of the world frame. Labels are the objects within ``range_m`` of the ego, in the vehicle
frame of each frame, labelled by :mod:`~sttrack.data.simulate.labels` (true box + a smooth
annotation error; velocity and acceleration derived from the labelled track, ground-relative,
along the vehicle axes); the true motion (exact derivatives of the trajectories) is kept in the
``sim_true_*`` columns, and the detector sees the truth.

Randomness: the scene seed gives four independent streams (world, sensor, detector, labels), so
the world and labels of a seed are identical for every detector profile, and the world and
detections for every label setting.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
from pathlib import Path

import numba
import numpy as np
from tqdm import tqdm

from sttrack.commands._common import parallel_map
from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.data.schema import TableKind
from sttrack.data.simulate import agents, sensor, world
from sttrack.data.simulate.config import PROFILE_NAMES, DetectorProfile, SimConfig
from sttrack.data.simulate.detector import (
    SOURCE_CLUTTER,
    SOURCE_GHOST,
    ObjectGrid,
    _wrap_angle,
    detect,
)
from sttrack.data.simulate.labels import label_objects
from sttrack.errors import InputError
from sttrack.geometry.transforms import make_pose

BURN_IN_S = 8.0
REACH_MARGIN_M = 110.0
OCCLUDER_MARGIN_M = 8.0


def scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index`` of a dataset simulated with ``seed``."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, np.uint64)[0])


def segment_name(seed: int, index: int) -> str:
    """Name of scene ``index`` of a dataset simulated with ``seed`` (unique across seeds)."""
    return f"sim-s{seed}-{index:04d}"


def _simulate_world(rng: np.random.Generator, cfg: SimConfig, burn: int, frames: int
                    ) -> tuple[world.VehiclePaths, world.StaticObjects, world.Walkers, np.ndarray,
                               np.ndarray]:
    """Draws the map and its agents and runs them for ``burn + frames`` steps.

    Returns:
        The vehicles (the ego first), parked vehicles, pedestrians, and the (S, N, 7) / (S, P, 7)
        map-frame states of vehicles and pedestrians over all S steps.
    """
    dt = cfg.dt_s
    steps = burn + frames
    roads = world.build_road_map(rng, cfg, steps * dt)
    router = world.Router(roads, cfg)
    u = rng.uniform()
    slow = cfg.ego_parked_prob <= u < cfg.ego_parked_prob + cfg.ego_slow_prob
    ego_v = rng.uniform(*(cfg.ego_slow_speed_mps if slow else cfg.ego_speed_mps))
    before = rng.uniform(*cfg.ego_start_before_m) + 0.75 * ego_v * BURN_IN_S
    ego, ego_leg = world.ego_path(rng, cfg, router, before, ego_v)
    clear_ahead = 60.0
    if rng.uniform() < cfg.ego_green_arrival_prob and ego.s_stop[0] > -0.5 * world.FAR:
        # most egos reach the junction during the segment, in a green phase, at the head of
        # their platoon (WOD's segments mostly show the ego driving through; the rest wait at
        # red): time the ego's arrival, then the signal cycle around it
        t_arr = BURN_IN_S + rng.uniform(0.05, 0.45) * frames * dt
        s_new = float(ego.s_stop[0]) - 2.5 - 0.85 * ego_v * t_arr
        if s_new > 5.0:
            g = int(ego.road[0])
            start = 0.0 if g == 0 else float(roads.green_s[0]) + roads.yellow_s + roads.all_red_s
            into = rng.uniform(0.15, 0.6) * float(roads.green_s[g])
            roads = dataclasses.replace(roads, offset_s=float((start + into - t_arr)
                                                               % roads.cycle_s))
            router.roads = roads
            clear_ahead = float(ego.s_stop[0]) - s_new + 10.0
            ego.s_init[:] = s_new
    signal, green_left = roads.signal_states(steps, dt)
    movers = world.moving_vehicles(rng, cfg, router)
    # keep the ego's spawn point (and, for a green arrival, its lane up to the junction) free
    gap = movers.s_init - ego.s_init[0]
    same = (movers.lane_id == ego.lane_id[0]) & (movers.lane_id >= 0)
    movers = movers.select(~(same & (gap > -25.0) & (gap < clear_ahead)))
    bikes = world.cyclists(rng, cfg, router)
    parked, curbside = world.parked_vehicles(rng, cfg, roads)
    s0 = float(ego.s_init[0])
    ego_park_len = router.roads.lane(ego_leg, True, -(float(roads.half_width_m[ego_leg])
                                                      + 0.5 * cfg.parking_width_m)).total
    # pull-outs where the ego will see them: ahead of it on its leg, or just past the junction
    window = [(ego_leg, True, s0 + 15.0, min(s0 + 160.0, ego_park_len))]
    window += [(b, False, 8.0, 70.0) for b in range(roads.legs) if b != ego_leg]
    pulls, pulled = world.pullouts(rng, cfg, router, parked, curbside, window, burn, frames)
    taken = np.zeros(len(parked), bool)
    taken[pulled] = True
    if u < cfg.ego_parked_prob:
        # a parked ego: it stands at a curb spot of its leg and may pull out during the segment
        free = curbside.leg == ego_leg
        spot, spot_idx = world.pullouts(rng, cfg, router, parked, world._Curbside(
            curbside.leg, curbside.inbound & free & ~taken[:len(curbside.leg)], curbside.s_park,
            curbside.forward), [(ego_leg, True, 20.0, ego_park_len - 20.0)], burn, frames,
            count=1, go_late=True)
        if len(spot):
            ego = spot
            ego.length[:], ego.width[:], ego.height[:] = 4.9, 1.95, 1.75
            ego.v_des[:] = rng.uniform(*cfg.ego_speed_mps)
            taken[spot_idx] = True
    parked = parked.select(~taken)
    # pedestrians that can come into view: within range (+ the occluder margin and the farthest
    # walk of a segment) of where the ego can drive
    ego_reach = float(max(ego.v_des[0], ego.v_init[0])) * steps * dt * 1.1 + 20.0
    ex, ey, _ = ego.curves[ego.curve[0]].pose_at(ego.s_init[0] + np.linspace(0, ego_reach, 40))
    peds = world.walkers(rng, cfg, roads, steps, np.stack([ex, ey], 1),
                         cfg.range_m + OCCLUDER_MARGIN_M + 2.3 * steps * dt)
    ped_states, on_road = agents.simulate_walkers(peds, green_left, dt)
    vehicles = world.VehiclePaths.concat([ego, movers, bikes, pulls])
    vehicles = vehicles.select(_reachable_near(vehicles, steps * dt, REACH_MARGIN_M))
    veh_states = agents.simulate_vehicles(vehicles, signal, ped_states[..., :2], dt, on_road,
                                          roads.left_phase(steps, dt))
    return vehicles, parked, peds, veh_states, ped_states


def _reachable_near(vehicles: world.VehiclePaths, total_s: float, margin_m: float) -> np.ndarray:
    """Vehicles whose reachable stretch of path comes within ``margin_m`` of the ego's (vehicle 0).

    The others can neither be seen nor lead a vehicle that is seen (a leader is within the
    follower's 90 m look-ahead), so they are not simulated.

    Returns:
        (N,) bool, True for the ego.
    """
    reach = np.maximum(vehicles.v_des, vehicles.v_init) * total_s * 1.1 + 20.0
    samples = np.linspace(0.0, 1.0, 24)
    s = vehicles.s_init[:, None] + reach[:, None] * samples[None, :]
    x, y, _ = world.poses_on_curves(vehicles.curves, vehicles.curve, s)
    d2 = _min_dist2(x, y, x[0].copy(), y[0].copy())
    keep = d2 <= margin_m ** 2
    keep[0] = True
    return keep


@numba.njit(cache=True)
def _comes_near(x: np.ndarray, y: np.ndarray, ego_x: np.ndarray, ego_y: np.ndarray,
                reach_m: float) -> np.ndarray:
    """(N,) bool: the (T, N) map positions come within ``reach_m`` of the ego on both axes."""
    frames, n = x.shape
    out = np.zeros(n, np.bool_)
    for i in range(n):
        for t in range(frames):
            if abs(x[t, i] - ego_x[t]) <= reach_m and abs(y[t, i] - ego_y[t]) <= reach_m:
                out[i] = True
                break
    return out


@numba.njit(cache=True)
def _min_dist2(x: np.ndarray, y: np.ndarray, x_ref: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
    """(N,) smallest squared distance from a row's (N, S) points to the (S,) reference points.

    Each distance is ``dx * dx + dy * dy``, as numpy's ``(d ** 2).sum(-1)`` of a pair computes it.
    """
    n, m = x.shape
    out = np.empty(n)
    for i in range(n):
        best = np.inf
        for a in range(m):
            for b in range(len(x_ref)):
                dx = x[i, a] - x_ref[b]
                dy = y[i, a] - y_ref[b]
                d = dx * dx + dy * dy
                if d < best:
                    best = d
        out[i] = best
    return out


@numba.njit(cache=True)
def _vehicle_frame_grid(veh: np.ndarray, veh_cols: np.ndarray, park_xy: np.ndarray,
                        park_h: np.ndarray, park_cols: np.ndarray, ped: np.ndarray,
                        ped_cols: np.ndarray, ego_x: np.ndarray, ego_y: np.ndarray,
                        c: np.ndarray, s: np.ndarray, ego_yaw: np.ndarray, sizes: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The objects' (T, A, 7) boxes, (T, A, 2) centres, speed and acceleration.

    In the vehicle frame of each frame: the columns ``veh_cols`` of the (T, N, 7) vehicle states,
    the parked vehicles ``park_cols`` (at rest) and the pedestrians ``ped_cols`` of their
    (T, P, 7) states, in that order; ``c``, ``s`` the cosine and sine of the ego yaw. Each
    offset and motion vector is rotated by -yaw as ``(c x + s y, -s x + c y)``, element for
    element, and the heading wrapped as ``wrap_angle`` does.
    """
    frames = len(ego_x)
    n_v, n_p = len(veh_cols), len(park_cols)
    n = n_v + n_p + len(ped_cols)
    boxes = np.empty((frames, n, 7))
    xy_v = np.empty((frames, n, 2))
    speed = np.empty((frames, n, 2))
    accel = np.empty((frames, n, 2))
    for t in range(frames):
        ct, st = c[t], s[t]
        for a in range(n):
            if a < n_v:
                src = veh[t, veh_cols[a]]
                x, y, h = src[0], src[1], src[2]
                vx, vy, ax, ay = src[3], src[4], src[5], src[6]
            elif a < n_v + n_p:
                q = park_cols[a - n_v]
                x, y, h = park_xy[q, 0], park_xy[q, 1], park_h[q]
                vx, vy, ax, ay = 0.0, 0.0, 0.0, 0.0
            else:
                src = ped[t, ped_cols[a - n_v - n_p]]
                x, y, h = src[0], src[1], src[2]
                vx, vy, ax, ay = src[3], src[4], src[5], src[6]
            dx, dy = x - ego_x[t], y - ego_y[t]
            bx = ct * dx + st * dy
            by = -st * dx + ct * dy
            xy_v[t, a, 0], xy_v[t, a, 1] = bx, by
            boxes[t, a, 0], boxes[t, a, 1] = bx, by
            boxes[t, a, 2] = 0.5 * sizes[a, 2]
            boxes[t, a, 3], boxes[t, a, 4], boxes[t, a, 5] = sizes[a, 0], sizes[a, 1], sizes[a, 2]
            boxes[t, a, 6] = _wrap_angle(h - ego_yaw[t])
            speed[t, a, 0], speed[t, a, 1] = ct * vx + st * vy, -st * vx + ct * vy
            accel[t, a, 0], accel[t, a, 1] = ct * ax + st * ay, -st * ax + ct * ay
    return boxes, xy_v, speed, accel


def simulate_segment(name: str, seed: int, config: SimConfig) -> Segment:
    """Simulates one segment; pure and deterministic in (name, seed, config).

    Args:
        name: segment name written in every row.
        seed: scene seed (see :func:`scene_seed`).
        config: world and detector configuration.

    Returns:
        The segment with labels, detections (with ``features`` and ``sim_*`` diagnostic columns)
        and poses.
    """
    cfg = config
    frames = cfg.frames
    dt = cfg.dt_s
    burn = int(round(BURN_IN_S / dt))
    ss_world, ss_sensor, ss_det = np.random.SeedSequence(seed).spawn(3)
    rng = np.random.default_rng(ss_world)

    vehicles, parked, peds, veh_states, ped_states = _simulate_world(rng, cfg, burn, frames)
    ped_states = ped_states[burn:]
    veh_states = veh_states[burn:]

    # ego poses: map frame placed at a random pose of the world
    ego_state = veh_states[:, 0]
    ego_xy, ego_yaw = ego_state[:, :2], ego_state[:, 2]
    world_from_map = make_pose(rng.uniform(-5000, 5000), rng.uniform(-5000, 5000),
                               rng.uniform(-np.pi, np.pi))
    c, s = np.cos(ego_yaw), np.sin(ego_yaw)
    map_from_vehicle = np.zeros((frames, 4, 4))
    map_from_vehicle[:, 0, 0], map_from_vehicle[:, 0, 1] = c, -s
    map_from_vehicle[:, 1, 0], map_from_vehicle[:, 1, 1] = s, c
    map_from_vehicle[:, 2, 2] = map_from_vehicle[:, 3, 3] = 1.0
    map_from_vehicle[:, 0, 3], map_from_vehicle[:, 1, 3] = ego_xy[:, 0], ego_xy[:, 1]
    poses = world_from_map[None] @ map_from_vehicle

    # every object on one frames x objects grid (map frame): moving, parked, pedestrians; only
    # objects that come near the ego matter (they are labelled or occlude)
    n_park = len(parked)
    n_ped = len(peds)
    reach_m = cfg.range_m + OCCLUDER_MARGIN_M
    ex, ey = np.ascontiguousarray(ego_xy[:, 0]), np.ascontiguousarray(ego_xy[:, 1])
    near_veh = _comes_near(veh_states[:, 1:, 0], veh_states[:, 1:, 1], ex, ey, reach_m)
    near_park = _comes_near(np.broadcast_to(parked.xy[:, 0], (frames, n_park)),
                            np.broadcast_to(parked.xy[:, 1], (frames, n_park)), ex, ey, reach_m)
    near_ped = _comes_near(ped_states[..., 0], ped_states[..., 1], ex, ey, reach_m)
    near = np.concatenate([near_veh, near_park, near_ped])
    sizes = np.concatenate([
        np.stack([vehicles.length[1:], vehicles.width[1:], vehicles.height[1:]], 1),
        np.stack([parked.length, parked.width, parked.height], 1),
        np.stack([peds.length, peds.width, peds.height], 1),
    ]).reshape(-1, 3)
    cls = np.concatenate([np.where(vehicles.kind[1:] == world.KIND_CYCLIST, 2, 0),
                          np.zeros(n_park, np.int64), np.ones(n_ped, np.int64)]).astype(np.int64)
    prefix = np.array(["V", "P", "C"])[cls]
    if len(cls):
        ids = np.char.add(prefix, np.char.zfill(np.arange(len(cls)).astype(str), 4)).astype(object)
    else:  # an empty world (np.char.zfill cannot take an empty array)
        ids = np.empty(0, object)

    sizes, cls, ids = sizes[near], cls[near], ids[near]
    # the vehicle-frame grid: moving vehicles, parked ones (at rest), pedestrians
    boxes, xy_v, speed, accel = _vehicle_frame_grid(
        np.ascontiguousarray(veh_states), np.flatnonzero(near_veh) + 1,
        np.ascontiguousarray(parked.xy, np.float64), np.ascontiguousarray(parked.heading, np.float64),
        np.flatnonzero(near_park), np.ascontiguousarray(ped_states), np.flatnonzero(near_ped),
        ex, ey, np.cos(ego_yaw), np.sin(ego_yaw), np.ascontiguousarray(ego_yaw),
        np.ascontiguousarray(sizes, np.float64))
    range_m = np.hypot(xy_v[..., 0], xy_v[..., 1])
    labelled = range_m <= cfg.range_m

    vis, dtheta, width_rad = sensor.visibility(boxes, range_m <= cfg.range_m + OCCLUDER_MARGIN_M,
                                               cfg.occlusion_bins, cfg.sensor_height_m)
    rng_sensor = np.random.default_rng(ss_sensor)
    reflectivity = np.exp(rng_sensor.normal(0.0, 0.3, len(cls)))
    points = sensor.point_counts(rng_sensor, range_m, width_rad, sizes[:, 2], vis, reflectivity,
                                 cfg.points_coef)
    points = np.where(labelled, points, 0)

    timestamps = cfg.timestamp_base_micros + np.arange(frames, dtype=np.int64) * int(round(dt * 1e6))
    # labels: annotated boxes and motion derived from them, from a fourth stream (issue 11)
    lab = label_objects(np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[3]), boxes,
                        labelled, poses, dt, cfg.labels, cfg.range_m)
    t_idx, a_idx = np.nonzero(lab.kept)
    flat = t_idx * len(cls) + a_idx  # the label rows of the grid, gathered flat (the same values)
    n_rows = frames * len(cls)
    types = np.asarray([1, 2, 4], np.int8)[cls]
    true_speed, true_accel = speed.reshape(n_rows, 2), accel.reshape(n_rows, 2)
    labels = BoxTable.from_columns(
        TableKind.LABELS, timestamps[t_idx], lab.boxes.reshape(n_rows, 7)[flat], types[a_idx],
        speed=lab.speed.reshape(n_rows, 2)[flat], accel=lab.accel.reshape(n_rows, 2)[flat],
        object_ids=ids[a_idx].tolist(),  # a list: from_columns' str() pass over it is faster
        num_lidar_points=points.reshape(n_rows)[flat],
        difficulty=np.zeros(len(t_idx), np.int8),
        extra={"sim_visibility": vis.reshape(n_rows)[flat].astype(np.float32),
               "sim_true_speed_x": true_speed[flat, 0], "sim_true_speed_y": true_speed[flat, 1],
               "sim_true_accel_x": true_accel[flat, 0], "sim_true_accel_y": true_accel[flat, 1]},
    )

    grid = ObjectGrid(boxes=boxes, speed=speed, accel=accel, labelled=labelled, points=points,
                      visibility=vis, dtheta=dtheta, cls=cls, object_ids=ids)
    det = detect(np.random.default_rng(ss_det), grid, cfg.detector, poses, cfg.range_m, cfg.dt_s)
    detections = BoxTable.from_columns(
        TableKind.DETECTIONS, timestamps[det.frame], det.boxes, det.types, speed=det.speed,
        accel=det.accel, scores=det.scores, features=det.features,
        feature_dim=cfg.detector.feature_dim,
        extra={
            "sim_object_id": det.object_ids,  # already an object array of str
            "sim_false_positive": np.isin(det.source, [SOURCE_CLUTTER, SOURCE_GHOST]),
            "sim_source": det.source,
        },
    )
    return Segment(name=name, timestamps_micros=timestamps, world_from_vehicle=poses,
                   detections=detections, labels=labels)


def _simulate_and_write(task: tuple[str, int, SimConfig, str]) -> str:
    name, seed, config, root = task
    DatasetFolder(root).write_segment(simulate_segment(name, seed, config))
    return name


def simulate_dataset(out: str | Path, scenes: int, frames: int = 200, seed: int = 0,
                     detector: str | None = "strong", workers: int = 1, progress: bool = True,
                     config: SimConfig | None = None) -> list[str]:
    """Simulates a dataset folder of ``scenes`` segments named ``sim-s{seed}-{i:04d}``.

    Scene ``i`` is seeded from ``np.random.SeedSequence([seed, i])``, so splits simulated with
    different seeds combine without name clashes, and identical arguments give identical bytes.
    The folder appears complete or not at all (written to a temporary sibling, then renamed).

    Args:
        out: output folder; must be absent or empty.
        scenes: number of segments (>= 1).
        frames: frames per segment (>= 1), 10 Hz.
        seed: dataset seed (>= 0).
        detector: detector profile name (``strong`` or ``weak``); None keeps ``config``'s.
        workers: parallel processes (>= 1).
        progress: show a progress bar on stderr.
        config: world configuration (default: :class:`SimConfig` defaults); ``frames`` (and
            ``detector`` unless None) override it.

    Returns:
        The segment names, in order.

    Raises:
        InputError: for bad arguments or a non-empty output folder.
    """
    for what, value, lo in (("scenes", scenes, 1), ("frames", frames, 1), ("workers", workers, 1),
                            ("seed", seed, 0)):
        if not isinstance(value, (int, np.integer)) or value < lo:
            raise InputError(f"{what} must be an integer >= {lo}, got {value!r}")
    if detector is not None and detector not in PROFILE_NAMES:
        raise InputError(f"unknown detector profile {detector!r}; choose one of "
                         f"{', '.join(PROFILE_NAMES)}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("output folder exists and is not empty; choose a new one or remove it",
                         path=out)
    cfg = (config if config is not None else SimConfig()).replace(frames=int(frames))
    if detector is not None:
        cfg = cfg.replace(detector=DetectorProfile.named(detector))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    names = [segment_name(seed, i) for i in range(scenes)]
    tasks = [(names[i], scene_seed(seed, i), cfg, str(tmp)) for i in range(scenes)]
    try:
        for _ in tqdm(parallel_map(_simulate_and_write, tasks, workers), total=scenes,
                      desc="simulate", unit="segment", disable=not progress, file=None):
            pass
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return names
