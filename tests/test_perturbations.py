"""Tests of the dataset copies the robustness experiment and the invariance tests use."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack import perturbations as P
from sttrack.data.io import DatasetFolder
from sttrack.tracking.base import detections_in_world
from tests.training.synthetic import labelled_segment


def _world_xy_and_motion(segment):
    """World-frame centres, headings, speeds of every detection (through the poses)."""
    out = [detections_in_world(f) for f in segment.frames()]
    return (np.concatenate([d.boxes for d in out]), np.concatenate([d.speed for d in out]),
            np.concatenate([d.accel for d in out]))


@pytest.mark.parametrize("degrees", [35.0, -120.0, 180.0], ids=["+35 deg", "-120 deg", "180 deg"])
def test_rotate_vehicle_frame_keeps_the_world(degrees):
    seg = labelled_segment("rot", frames=5, objects=4, seed=1)
    seg.detections.speed[::3] = np.nan  # null detector motion stays null
    rot = P.rotate_vehicle_frame(seg, np.radians(degrees))
    yaw = np.radians(degrees)
    c, s = np.cos(yaw), np.sin(yaw)
    np.testing.assert_allclose(rot.labels.boxes[:, 0],
                               c * seg.labels.boxes[:, 0] - s * seg.labels.boxes[:, 1])
    np.testing.assert_allclose(rot.labels.speed[:, 1],
                               s * seg.labels.speed[:, 0] + c * seg.labels.speed[:, 1])
    assert (rot.labels.boxes[:, 6] >= -np.pi).all() and (rot.labels.boxes[:, 6] < np.pi).all()
    assert np.isnan(rot.detections.speed[::3]).all()
    a, b = _world_xy_and_motion(seg), _world_xy_and_motion(rot)
    for x, y in zip(a, b, strict=True):
        x, y = x.copy(), y.copy()
        if x.shape[1] == 7:
            x[:, 6] = np.angle(np.exp(1j * (y[:, 6] - x[:, 6])))  # heading difference, wrapped
            y[:, 6] = 0.0
        np.testing.assert_allclose(y, x, atol=1e-9)
    # and back
    back = P.rotate_vehicle_frame(rot, -yaw)
    np.testing.assert_allclose(back.world_from_vehicle, seg.world_from_vehicle, atol=1e-12)
    np.testing.assert_allclose(back.detections.boxes[:, :6], seg.detections.boxes[:, :6],
                               atol=1e-9)


def test_rotate_world_turns_the_poses_only():
    seg = labelled_segment("w", frames=4, objects=3, seed=2)
    rot = P.rotate_world(seg, 1.0)
    np.testing.assert_array_equal(rot.detections.boxes, seg.detections.boxes)
    np.testing.assert_allclose(np.hypot(*rot.world_from_vehicle[:, :2, 3].T),
                               np.hypot(*seg.world_from_vehicle[:, :2, 3].T))
    assert not np.allclose(rot.world_from_vehicle, seg.world_from_vehicle)


def test_without_appearance_and_detector_motion():
    seg = labelled_segment("n", frames=4, objects=3, seed=3)
    a = P.without_appearance(seg)
    assert a.detections.features.shape == seg.detections.features.shape
    assert np.isnan(a.detections.features).all() and not a.detections.feature_valid.any()
    np.testing.assert_array_equal(a.detections.speed, seg.detections.speed)
    m = P.without_detector_motion(seg)
    assert np.isnan(m.detections.speed).all() and np.isnan(m.detections.accel).all()
    np.testing.assert_array_equal(m.detections.features, seg.detections.features)
    np.testing.assert_array_equal(m.labels.speed, seg.labels.speed)  # the truth keeps its motion


def test_drop_frames_is_seeded_and_keeps_the_first_frame(tmp_path):
    seg = labelled_segment("d", frames=40, objects=3, seed=4)
    out = P.drop_frames(seg, 0.1, seed=7)
    assert len(out.timestamps_micros) == 36 and out.timestamps_micros[0] == seg.timestamps_micros[0]
    kept = set(out.timestamps_micros.tolist())
    assert set(out.detections.timestamps_micros.tolist()) <= kept
    assert set(out.labels.timestamps_micros.tolist()) == kept & set(
        seg.labels.timestamps_micros.tolist())
    same = P.drop_frames(seg, 0.1, seed=7)
    np.testing.assert_array_equal(same.timestamps_micros, out.timestamps_micros)
    other = P.drop_frames(seg, 0.1, seed=8)
    assert not np.array_equal(other.timestamps_micros, out.timestamps_micros)
    # the copy is a valid dataset: it writes and reads back
    folder = DatasetFolder(tmp_path / "data")
    folder.write_segment(out)
    back = folder.read_segment("d")
    np.testing.assert_array_equal(back.timestamps_micros, out.timestamps_micros)
    with pytest.raises(ValueError, match="fraction"):
        P.drop_frames(seg, 1.0)
