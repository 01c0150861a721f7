"""Synthetic segments with exact world trajectories, built in memory for tracker tests."""

from __future__ import annotations

import numpy as np

from sttrack.data.io import BoxTable, Segment
from sttrack.data.schema import TableKind
from sttrack.geometry.transforms import inverse_pose, make_pose, rotate_vectors_2d, transform_boxes

DT = 0.1


def segment_from_world(
    world_boxes: np.ndarray,
    types: np.ndarray,
    *,
    ego_speed: float = 10.0,
    ego_yaw_rate: float = 0.0,
    noise_m: float = 0.0,
    scores: np.ndarray | None = None,
    present: np.ndarray | None = None,
    det_speed_world: np.ndarray | None = None,
    seed: int = 0,
    name: str = "synth",
) -> Segment:
    """Detections of K objects over F frames, seen from an ego driving an arc.

    Args:
        world_boxes: (F, K, 7) true world-frame boxes.
        types: (K,) object types.
        ego_speed: ego speed, m/s.
        ego_yaw_rate: ego turn rate, rad/s.
        noise_m: std of white noise added to detected centres.
        scores: (F, K) detection scores (default 0.9).
        present: (F, K) bool: which objects are detected per frame (default all).
        det_speed_world: (F, K, 2) detector velocity estimates in world axes (default null).
        seed: noise seed.
        name: segment name.
    """
    f, k, _ = world_boxes.shape
    rng = np.random.default_rng(seed)
    ts = 1_000_000 + np.arange(f, dtype=np.int64) * int(DT * 1e6)
    yaw = ego_yaw_rate * DT * np.arange(f)
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], 1) * ego_speed * DT, axis=0)
    poses = np.stack([make_pose(xy[i, 0], xy[i, 1], yaw[i]) for i in range(f)])
    scores = np.full((f, k), 0.9) if scores is None else scores
    present = np.ones((f, k), bool) if present is None else np.asarray(present, bool)
    rows_t, rows_b, rows_ty, rows_s, rows_v = [], [], [], [], []
    for i in range(f):
        sel = present[i]
        boxes = world_boxes[i, sel].copy()
        boxes[:, :2] += rng.normal(scale=noise_m, size=(sel.sum(), 2)) if noise_m else 0.0
        vehicle_from_world = inverse_pose(poses[i])
        rows_b.append(transform_boxes(vehicle_from_world, boxes))
        rows_t.append(np.full(sel.sum(), ts[i]))
        rows_ty.append(types[sel])
        rows_s.append(scores[i, sel])
        v = (np.full((sel.sum(), 2), np.nan) if det_speed_world is None
             else rotate_vectors_2d(vehicle_from_world, det_speed_world[i, sel]))
        rows_v.append(v)
    det = BoxTable.from_columns(
        TableKind.DETECTIONS, np.concatenate(rows_t), np.concatenate(rows_b).reshape(-1, 7),
        np.concatenate(rows_ty), scores=np.concatenate(rows_s), speed=np.concatenate(rows_v))
    return Segment(name, ts, poses, det, None)


def trajectory(frames: int, x0: float, y0: float, vx: float, vy: float, ax: float = 0.0,
               ay: float = 0.0, size=(4.5, 2.0, 1.6), z: float = 1.0) -> np.ndarray:
    """(F, 7) world boxes of a constant-acceleration object (heading along its velocity)."""
    t = np.arange(frames) * DT
    x = x0 + vx * t + 0.5 * ax * t * t
    y = y0 + vy * t + 0.5 * ay * t * t
    heading = np.arctan2(vy + ay * t, vx + ax * t) if (vx or vy or ax or ay) else np.zeros(frames)
    out = np.zeros((frames, 7))
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    out[:, 3:6] = size
    out[:, 6] = heading
    return out


def to_world_motion(segment: Segment, tracks: BoxTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Track boxes, speed and accel mapped back to world (for checking against the truth)."""
    idx = np.searchsorted(segment.timestamps_micros, tracks.timestamps_micros)
    boxes = np.zeros_like(tracks.boxes)
    speed = np.zeros_like(tracks.speed)
    accel = np.zeros_like(tracks.accel)
    for fi in np.unique(idx):
        rows = idx == fi
        pose = segment.world_from_vehicle[fi]
        boxes[rows] = transform_boxes(pose, tracks.boxes[rows])
        speed[rows] = rotate_vectors_2d(pose, tracks.speed[rows])
        accel[rows] = rotate_vectors_2d(pose, tracks.accel[rows])
    return boxes, speed, accel
