"""Shared fixtures: small hand-made segments written through the real I/O layer."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.data.schema import TableKind
from sttrack.geometry.transforms import make_pose


def tiny_segment(name: str = "seg0", frames: int = 3, feature_dim: int = 4) -> Segment:
    """Two objects over a few frames with detections for each, ego driving along x."""
    ts = np.arange(frames, dtype=np.int64) * 100_000 + 1_000_000
    poses = np.stack([make_pose(1.0 * i, 0.0, 0.0) for i in range(frames)])
    rows_t = np.repeat(ts, 2)
    boxes = np.tile([[10.0, 2.0, 1.0, 4.5, 2.0, 1.6, 0.1], [5.0, -3.0, 0.9, 0.8, 0.8, 1.8, -1.0]],
                    (frames, 1))
    labels = BoxTable.from_columns(
        TableKind.LABELS, rows_t, boxes, np.tile([1, 2], frames),
        speed=np.zeros((2 * frames, 2)), accel=np.zeros((2 * frames, 2)),
        object_ids=np.tile(["car", "ped"], frames), num_lidar_points=np.tile([100, 3], frames),
    )
    feats = np.random.default_rng(0).normal(size=(2 * frames, feature_dim)).astype(np.float32)
    feats[1] = np.nan  # one null embedding
    speed = np.zeros((2 * frames, 2))
    speed[0] = np.nan  # one null speed
    dets = BoxTable.from_columns(
        TableKind.DETECTIONS, rows_t, boxes + 0.05, np.tile([1, 2], frames),
        scores=np.full(2 * frames, 0.9), speed=speed, accel=np.zeros((2 * frames, 2)),
        features=feats,
    )
    return Segment(name, ts, poses, dets, labels)


@pytest.fixture()
def tiny_dataset(tmp_path):
    """A dataset folder with two tiny segments; returns its path."""
    folder = DatasetFolder(tmp_path / "data")
    folder.write_segment(tiny_segment("seg0"))
    folder.write_segment(tiny_segment("seg1", frames=4))
    return folder.root
