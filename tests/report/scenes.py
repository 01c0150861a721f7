"""Hand-made moving scenes and eval results for the report tests (no simulator, no evaluator)."""

from __future__ import annotations

import numpy as np

from sttrack.data.io import BoxTable, Segment
from sttrack.data.schema import TableKind
from sttrack.geometry.transforms import inverse_pose, make_pose, rotate_vectors_2d, transform_points


def moving_segment(frames: int = 30, name: str = "scene") -> tuple[Segment, dict[str, BoxTable]]:
    """An ego driving along x at 5 m/s, a car braking ahead, a parked car, a walking pedestrian.

    Returns the segment (labels, detections) and two trackers' tracks: "good" (gt plus small
    noise) and "noisy" (more noise, velocity lagging, one id switch on the pedestrian).
    """
    dt = 0.1
    t = np.arange(frames) * dt
    ts = (1_000_000 + np.arange(frames) * 100_000).astype(np.int64)
    ego_x = 5.0 * t
    poses = np.stack([make_pose(x, 0.0, 0.0) for x in ego_x])
    # world-frame trajectories: (frames, 2) position, velocity, acceleration
    car_a = np.where(t < 1.5, 0.0, -2.0)[:, None] * [1.0, 0.0]
    car_v = np.column_stack([10.0 + np.cumsum(car_a[:, 0]) * dt - car_a[0, 0] * dt,
                             np.zeros(frames)])
    car_p = np.column_stack([15.0 + np.cumsum(car_v[:, 0]) * dt, np.full(frames, 3.5)])
    ped_v = np.tile([0.2, -1.2], (frames, 1))
    ped_p = np.array([25.0, 6.0]) + ped_v * t[:, None]
    objects = [
        ("car", 1, car_p, car_v, car_a, [4.6, 2.0, 1.6], 0.0),
        ("parked", 1, np.tile([8.0, -4.0], (frames, 1)), np.zeros((frames, 2)),
         np.zeros((frames, 2)), [4.4, 1.9, 1.5], 0.05),
        ("ped", 2, ped_p, ped_v, np.zeros((frames, 2)), [0.8, 0.7, 1.8], -1.4),
    ]
    rows = []
    for oid, typ, p, v, a, size, heading in objects:
        for k in range(frames):
            vehicle_from_world = inverse_pose(poses[k])
            c = transform_points(vehicle_from_world, np.array([[p[k, 0], p[k, 1], 0.9]]))[0]
            vk = rotate_vectors_2d(vehicle_from_world, v[k:k + 1])[0]
            ak = rotate_vectors_2d(vehicle_from_world, a[k:k + 1])[0]
            rows.append((ts[k], oid, typ, [*c, *size, heading], vk, ak))
    rows.sort(key=lambda r: r[0])
    rts = [r[0] for r in rows]
    boxes = np.array([r[3] for r in rows])
    types = [r[2] for r in rows]
    labels = BoxTable.from_columns(
        TableKind.LABELS, rts, boxes, types, object_ids=[r[1] for r in rows],
        speed=np.array([r[4] for r in rows]), accel=np.array([r[5] for r in rows]),
        num_lidar_points=np.full(len(rows), 50))
    rng = np.random.default_rng(0)
    dets = BoxTable.from_columns(
        TableKind.DETECTIONS, rts, boxes + rng.normal(0, 0.1, boxes.shape) * [1, 1, 0, 0, 0, 0, 0],
        types, scores=np.full(len(rows), 0.8))

    def tracks(noise: float, lag: float, switch: bool) -> BoxTable:
        ids = np.array([r[1] for r in rows], dtype=object)
        if switch:
            late = (ids == "ped") & (np.array(rts) >= ts[frames // 2])
            ids[late] = "ped-b"
        return BoxTable.from_columns(
            TableKind.TRACKS, rts, boxes + rng.normal(0, noise, boxes.shape) * [1, 1, 0, 0, 0, 0, 0],
            types, object_ids=[f"t-{i}" for i in ids], scores=np.full(len(rows), 0.9),
            speed=labels.speed * (1 - lag) + rng.normal(0, noise, (len(rows), 2)),
            accel=labels.accel * (1 - lag) + rng.normal(0, 2 * noise, (len(rows), 2)))

    segment = Segment(name, ts, poses, dets, labels)
    return segment, {"good": tracks(0.05, 0.0, False), "noisy": tracks(0.2, 0.3, True)}


def _class(mota, smota, fp, miss, mm, vel, acc):
    def state(values, n):
        return {**dict(zip(("static", "slow", "fast", "all"), values, strict=True)),
                "num_large_errors": n}

    return {"num_objects_gt": 1000, "mota": mota, "motp": 0.2, "fp": fp, "miss": miss,
            "mismatch": mm, "score_cutoff": 0.5, "s_mota": smota, "s_mota_score_cutoff": 0.4,
            "idf1": 0.7, "hota": 0.6,
            "motp_s": {"position": state([0.1, 0.2, 0.3, 0.2], 5),
                       "velocity": state(vel[:4], vel[4]), "acceleration": state(acc[:4], acc[4])}}


def paper_results() -> dict[str, dict]:
    """The paper's Tables I and II numbers (as fractions, as `eval --json` writes them)."""
    return {
        "KF": {"level": 2, "classes": {
            "vehicle": _class(0.565, 0.346, 0.106, 0.328, 0.001, [0.117, 0.271, 0.260, 0.176, 1890],
                              [0.217, 0.683, 0.665, 0.418, 25050]),
            "pedestrian": _class(0.597, 0.418, 0.101, 0.296, 0.005,
                                 [0.116, 0.15, 0.183, 0.149, 25], [0.212, 0.345, 0.422, 0.336, 6930])}},
        "state-head": {"level": 2, "classes": {
            "vehicle": _class(0.55, 0.30, 0.11, 0.33, 0.002, [0.016, 0.258, 0.372, 0.098, 3063],
                              [0.013, 0.864, 0.758, 0.179, 11089]),
            "pedestrian": _class(0.58, 0.35, 0.11, 0.30, 0.004, [0.061, 0.179, 0.307, 0.162, 147],
                                 [0.066, 0.155, 0.340, 0.135, 121])}},
        "STT": {"level": 2, "classes": {
            "vehicle": _class(0.582, 0.480, 0.104, 0.313, 0.001, [0.049, 0.214, 0.235, 0.095, 794],
                              [0.026, 0.425, 0.412, 0.116, 1528]),
            "pedestrian": _class(0.599, 0.552, 0.102, 0.296, 0.003, [0.066, 0.112, 0.205, 0.100, 39],
                                 [0.082, 0.155, 0.324, 0.141, 27])}},
    }
