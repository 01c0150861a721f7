"""A world with no objects at all (no traffic, parked cars, pedestrians or cyclists) is valid:
its segment has no labels, only the detector's false positives, and the rest of the pipeline
takes it (it raised in ``np.char.zfill`` on the empty id array before)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sttrack.data.io import DatasetFolder
from sttrack.data.simulate import core
from sttrack.tracking.base import build_tracker, track_segment

EMPTY = dataclasses.replace(
    core.SimConfig(), frames=20, parking_occupancy=(0.0, 0.0), parking_lot_prob=0.0,
    pedestrians_per_100m=(0.0, 0.0), cyclists=(0, 0), moving_spacing_m=(1e5, 1e5),
    pullouts=(0, 0))


def test_empty_world_has_only_false_positives(tmp_path) -> None:  # type: ignore[no-untyped-def]
    seg = core.simulate_segment("empty", 1, EMPTY)
    assert len(seg) == 20 and len(seg.labels) == 0
    det = seg.detections
    assert len(det) > 0
    assert det.extra["sim_false_positive"].astype(bool).all()
    again = core.simulate_segment("empty", 1, EMPTY)
    assert np.array_equal(again.detections.boxes, det.boxes)
    folder = DatasetFolder(tmp_path / "data")
    folder.write_segment(seg)
    back = folder.read_segment("empty")
    assert len(back.labels) == 0 and len(back.detections) == len(det)
    tracks, _ = track_segment(build_tracker("kf"), back)
    assert np.isfinite(tracks.boxes).all()
