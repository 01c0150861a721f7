"""Labelled synthetic segments (exact trajectories, noisy detections, misses, false positives)."""

from __future__ import annotations

import numpy as np

from sttrack.data.io import BoxTable, Segment
from sttrack.data.schema import TableKind
from sttrack.geometry.transforms import inverse_pose, make_pose, pose_yaw

DT = 0.1


def labelled_segment(name: str = "syn", frames: int = 30, objects: int = 6, seed: int = 0,
                     miss_rate: float = 0.1, fp_per_frame: float = 1.0, noise_m: float = 0.1,
                     feature_dim: int = 4, ego_speed: float = 5.0) -> Segment:
    """K objects (vehicles and pedestrians) moving with constant acceleration around a driving ego.

    Detections: centre noise ``noise_m``, each object missed with ``miss_rate``, Poisson false
    positives near the objects; appearance = per-object latent + noise (FPs: random); detector
    velocity = true velocity + noise.
    """
    rng = np.random.default_rng(seed)
    ts = 1_000_000 + np.arange(frames, dtype=np.int64) * int(DT * 1e6)
    t = np.arange(frames) * DT
    yaw_e = 0.05 * t
    poses = np.stack([make_pose(ego_speed * ti, 0.3 * ti, yaw_e[i]) for i, ti in enumerate(t)])
    types = np.where(np.arange(objects) % 3 == 2, 2, 1).astype(np.int8)
    p0 = rng.uniform(-30, 30, size=(objects, 2))
    v0 = rng.normal(scale=np.where(types == 1, 5.0, 1.0)[:, None], size=(objects, 2))
    a0 = rng.normal(scale=0.5, size=(objects, 2))
    pos = p0[None] + v0[None] * t[:, None, None] + 0.5 * a0[None] * t[:, None, None] ** 2
    vel = v0[None] + a0[None] * t[:, None, None]
    acc = np.broadcast_to(a0[None], pos.shape)
    size = np.where(types[:, None] == 1, [4.5, 2.0, 1.6], [0.8, 0.8, 1.8])
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    latent = rng.normal(size=(objects, feature_dim)).astype(np.float32)

    lab_rows: dict[str, list] = {k: [] for k in ("t", "box", "type", "v", "a", "id")}
    det_rows: dict[str, list] = {k: [] for k in ("t", "box", "type", "v", "f", "s")}
    for i in range(frames):
        vfw = inverse_pose(poses[i])
        yaw = pose_yaw(vfw)
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s], [s, c]])
        xy = pos[i] @ vfw[:2, :2].T + vfw[:2, 3]
        boxes = np.column_stack([xy, np.full(objects, 1.0), size, heading[i] + yaw])
        lab_rows["t"].append(np.full(objects, ts[i]))
        lab_rows["box"].append(boxes)
        lab_rows["type"].append(types)
        lab_rows["v"].append(vel[i] @ rot.T)
        lab_rows["a"].append(acc[i] @ rot.T)
        lab_rows["id"].append(np.array([f"o{j}" for j in range(objects)], dtype=object))
        seen = rng.random(objects) >= miss_rate
        dboxes = boxes[seen].copy()
        dboxes[:, :2] += rng.normal(scale=noise_m, size=(seen.sum(), 2))
        n_fp = rng.poisson(fp_per_frame)
        host = rng.integers(0, objects, n_fp)
        fp = boxes[host].copy()
        fp[:, :2] += rng.uniform(-4, 4, size=(n_fp, 2))
        det_rows["t"].append(np.full(seen.sum() + n_fp, ts[i]))
        det_rows["box"].append(np.concatenate([dboxes, fp]))
        det_rows["type"].append(np.concatenate([types[seen], types[host]]))
        dv = (vel[i][seen] @ rot.T) + rng.normal(scale=0.2, size=(seen.sum(), 2))
        det_rows["v"].append(np.concatenate([dv, np.zeros((n_fp, 2))]))
        feats = np.concatenate([latent[seen] + 0.1 * rng.normal(size=(seen.sum(), feature_dim)),
                                rng.normal(size=(n_fp, feature_dim))]).astype(np.float32)
        det_rows["f"].append(feats)
        det_rows["s"].append(np.concatenate([rng.uniform(0.6, 1.0, seen.sum()),
                                             rng.uniform(0.1, 0.6, n_fp)]))
    cat = {k: np.concatenate(v) for k, v in lab_rows.items()}
    labels = BoxTable.from_columns(TableKind.LABELS, cat["t"], cat["box"], cat["type"],
                                   speed=cat["v"], accel=cat["a"], object_ids=cat["id"],
                                   num_lidar_points=np.full(len(cat["t"]), 50))
    d = {k: np.concatenate(v) for k, v in det_rows.items()}
    dets = BoxTable.from_columns(TableKind.DETECTIONS, d["t"], d["box"], d["type"], speed=d["v"],
                                 accel=np.zeros_like(d["v"]), scores=d["s"], features=d["f"])
    return Segment(name, ts, poses, dets, labels)
