"""A small synthetic split with a turning ego and two noisy trackers, shared by the view tests.

Written through the real I/O layer; no simulator or tracker runs, so the tests stay fast and do
not move when those change. The trackers' errors are the ones a replay must show: box noise,
dropped frames, id switches, false tracks, low scores, a duplicated id.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sttrack.data.io import BoxTable, DatasetFolder, Segment, write_table
from sttrack.data.schema import TableKind
from sttrack.geometry.transforms import inverse_pose, make_pose, rotate_vectors_2d, transform_points

SIZES = {1: (4.6, 2.0, 1.6), 2: (0.8, 0.7, 1.8), 4: (1.8, 0.7, 1.7)}


def synthetic_segment(name: str, frames: int, seed: int, n_obj: int = 40
                      ) -> tuple[Segment, dict[str, BoxTable]]:
    """An ego turning left at 6 m/s among ``n_obj`` objects; labels, detections, two trackers."""
    rng = np.random.default_rng(seed)
    dt = 0.1
    ts = (1_000_000 + np.arange(frames) * 100_000).astype(np.int64)
    ego_yaw = 0.3 + 0.02 * np.arange(frames)
    ego_xy = np.cumsum(6.0 * dt * np.stack([np.cos(ego_yaw), np.sin(ego_yaw)], 1), 0) + [500, -200]
    poses = np.stack([make_pose(x, y, a, 0.3) for (x, y), a in zip(ego_xy, ego_yaw, strict=True)])
    types = rng.choice([1, 1, 1, 2, 2, 4], n_obj)
    start = ego_xy[0] + rng.uniform(-50, 50, (n_obj, 2))
    vel = rng.normal(0, 1, (n_obj, 2)) * np.where(types == 1, 6.0, 1.0)[:, None]
    vel[: n_obj // 3] = 0.0  # parked
    acc = rng.normal(0, 0.5, (n_obj, 2))
    heading = np.where(np.hypot(*vel.T) > 0, np.arctan2(vel[:, 1], vel[:, 0]),
                       rng.uniform(-np.pi, np.pi, n_obj))
    lab_rows, det_rows = [], []
    trk_rows: dict[str, list] = {"kf": [], "sh": []}
    switch_at = {"kf": frames // 2, "sh": frames // 3}
    for f in range(frames):
        vehicle_from_world = inverse_pose(poses[f])
        t = f * dt
        p_world = start + vel * t + 0.5 * acc * t * t
        v_world = vel + acc * t
        c = transform_points(vehicle_from_world, np.column_stack([p_world, np.full(n_obj, 0.9)]))
        v = rotate_vectors_2d(vehicle_from_world, v_world)
        a = rotate_vectors_2d(vehicle_from_world, acc)
        yaw = heading - ego_yaw[f]
        for i in range(n_obj):
            size = SIZES[int(types[i])]
            box = [*c[i], *size, yaw[i]]
            lab_rows.append((ts[f], f"gt{i}", types[i], box, v[i], a[i], int(rng.integers(0, 60))))
            if rng.random() < 0.85:
                noisy = np.array(box) + np.r_[rng.normal(0, 0.08, 2), np.zeros(5)]
                det_rows.append((ts[f], types[i], noisy, float(rng.uniform(0.2, 1.0)),
                                 v[i] if i % 3 else [np.nan, np.nan], a[i]))
            for k, (tracker, rows) in enumerate(trk_rows.items()):
                if rng.random() < 0.1 + 0.05 * k:
                    continue  # dropped
                noise = 0.05 + 0.1 * k
                box_t = np.array(box) + np.r_[rng.normal(0, noise, 2), np.zeros(5)]
                tid = f"{tracker}-{i}" + ("b" if i % 7 == 0 and f >= switch_at[tracker] else "")
                rows.append((ts[f], tid, types[i], box_t, float(rng.uniform(0.3, 1.0)),
                             v[i] + rng.normal(0, 0.3, 2), a[i] + rng.normal(0, 0.3, 2)))
        for k, rows in enumerate(trk_rows.values()):
            for j in range(2 + k):  # false tracks
                fp = [*rng.uniform(-40, 40, 2), 0.9, 4.5, 2.0, 1.6, rng.uniform(-np.pi, np.pi)]
                rows.append((ts[f], f"ghost{j}", 1, np.array(fp), float(rng.uniform(0.1, 0.6)),
                             [0.0, 0.0], [np.nan, np.nan]))
        det_rows.append((ts[f], 1, np.array([30.0, 30.0, 0.9, 4.5, 2.0, 1.6, 0.0]), 0.15,
                         [np.nan, np.nan], [np.nan, np.nan]))
    last = trk_rows["kf"][-1]
    trk_rows["kf"].append(last)  # a duplicated id within a frame
    labels = BoxTable.from_columns(
        TableKind.LABELS, [r[0] for r in lab_rows], np.array([r[3] for r in lab_rows]),
        [r[2] for r in lab_rows], object_ids=[r[1] for r in lab_rows],
        speed=np.array([r[4] for r in lab_rows]), accel=np.array([r[5] for r in lab_rows]),
        num_lidar_points=np.array([r[6] for r in lab_rows]))
    dets = BoxTable.from_columns(
        TableKind.DETECTIONS, [r[0] for r in det_rows], np.array([r[2] for r in det_rows]),
        [r[1] for r in det_rows], scores=np.array([r[3] for r in det_rows]),
        speed=np.array([r[4] for r in det_rows], float), accel=np.array([r[5] for r in det_rows]),
        feature_dim=0)
    tracks = {
        tracker: BoxTable.from_columns(
            TableKind.TRACKS, [r[0] for r in rows], np.array([r[3] for r in rows]),
            [r[2] for r in rows], object_ids=[r[1] for r in rows],
            scores=np.array([r[4] for r in rows]), speed=np.array([r[5] for r in rows], float),
            accel=np.array([r[6] for r in rows], float))
        for tracker, rows in trk_rows.items()}
    return Segment(name, ts, poses, dets, labels), tracks


@pytest.fixture(scope="session")
def sim_run(tmp_path_factory) -> dict[str, Path]:
    """A dataset folder of two synthetic segments (40 and 30 frames) and two tracks folders."""
    root = tmp_path_factory.mktemp("view_run")
    folder = DatasetFolder(root / "data")
    for name, frames, seed in (("seg-a", 40, 1), ("seg-b", 30, 2)):
        segment, tracks = synthetic_segment(name, frames, seed)
        folder.write_segment(segment)
        for tracker, table in tracks.items():
            write_table(root / tracker / f"{name}.parquet", TableKind.TRACKS, name, table)
    return {"data": folder.root, "kf": root / "kf", "sh": root / "sh"}
