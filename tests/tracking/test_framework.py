"""The shared framework: assignment, life cycle, ego-motion helpers, registry."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.io import BoxTable, Frame
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.geometry.transforms import make_pose
from sttrack.tracking.association import assign
from sttrack.tracking.base import (
    TRACKERS,
    build_tracker,
    check_frame_order,
    detections_in_world,
    tracks_table,
    valid_detections,
)
from sttrack.tracking.lifecycle import Lifecycle, LifecycleConfig


@pytest.mark.parametrize(
    ("cost", "ttypes", "dtypes", "gate", "pairs"),
    [
        ([[1.0, 5.0], [5.0, 1.0]], [1, 1], [1, 1], 10.0, [(0, 0), (1, 1)]),
        ([[1.0, 0.5], [0.6, 9.0]], [1, 1], [1, 1], 10.0, [(0, 1), (1, 0)]),
        ([[1.0, 5.0], [5.0, 1.0]], [1, 2], [2, 1], 10.0, [(0, 1), (1, 0)]),
        ([[1.0, 5.0], [5.0, 20.0]], [1, 1], [1, 1], 4.0, [(0, 0)]),
        ([[np.inf, 1.0]], [1], [1, 1], 4.0, [(0, 1)]),
        ([[3.0, 3.5], [1.0, 9.0]], [1, 1], [1, 1], 4.0, [(0, 1), (1, 0)]),
        (np.zeros((0, 3)), [], [1, 1, 1], 4.0, []),
        (np.zeros((2, 0)), [1, 1], [], 4.0, []),
    ],
    ids=["diagonal", "crossed", "class gate", "cost gate", "inf cost", "global optimum",
         "no tracks", "no detections"],
)
def test_assign(cost, ttypes, dtypes, gate, pairs):
    cost = np.asarray(cost, float)
    a = assign(cost, np.asarray(ttypes, np.int8), np.asarray(dtypes, np.int8), gate)
    assert sorted(zip(a.tracks.tolist(), a.detections.tolist(), strict=True)) == pairs
    m, n = cost.shape
    assert sorted(a.unmatched_tracks.tolist() + a.tracks.tolist()) == list(range(m))
    assert sorted(a.unmatched_detections.tolist() + a.detections.tolist()) == list(range(n))


def test_lifecycle_rules():
    life = Lifecycle(LifecycleConfig(birth_score=0.5, min_hits=3, max_age=2, max_coast_output=1,
                                     score_decay=0.5))
    # frame 0: two births (early frames are confirmed at once)
    life.update(np.zeros(0, int), np.zeros(0))
    assert life.birth_mask(np.array([0.9, 0.4])).tolist() == [True, False]
    life.birth(np.array([1], np.int8), np.array([0.9]))
    assert life.output_mask().tolist() == [True]
    for _ in range(3):  # frames 1..3: track 0 updated; frame 3 births a tentative track
        life.update(np.array([0]), np.array([0.8]))
        life.compact()
    life.birth(np.array([2], np.int8), np.array([0.7]))
    assert life.ids.tolist() == [0, 1]
    assert life.output_mask().tolist() == [True, False]  # not confirmed after the early frames
    # frame 4: nobody matched: tentative track 1 dies at once, track 0 coasts with decay
    life.update(np.zeros(0, int), np.zeros(0))
    keep = life.compact()
    assert keep.tolist() == [True, False]
    assert life.scores.tolist() == pytest.approx([0.4])
    assert life.output_mask().tolist() == [True]
    life.update(np.zeros(0, int), np.zeros(0))  # second miss: alive, not output
    assert life.compact().tolist() == [True]
    assert life.output_mask().tolist() == [False]
    life.update(np.zeros(0, int), np.zeros(0))  # third miss > max_age: dies
    assert life.compact().tolist() == [False]
    assert len(life) == 0
    life.birth(np.array([1], np.int8), np.array([0.9]))
    assert life.ids.tolist() == [2]  # ids are never reused within a segment
    life.reset()
    life.birth(np.array([1], np.int8), np.array([0.9]))
    assert life.ids.tolist() == [0]


def test_lifecycle_counter_is_per_instance():
    a, b = Lifecycle(LifecycleConfig()), Lifecycle(LifecycleConfig())
    a.birth(np.array([1, 1], np.int8), np.array([0.9, 0.9]))
    b.birth(np.array([1], np.int8), np.array([0.9]))
    assert a.ids.tolist() == [0, 1] and b.ids.tolist() == [0]


def _frame(pose, boxes, types, speed=None, ts=1_000_000, index=0):
    n = len(boxes)
    det = BoxTable.from_columns(TableKind.DETECTIONS, np.full(n, ts), np.asarray(boxes, float),
                                types, scores=np.full(n, 0.9), speed=speed)
    return Frame("s", index, ts, pose, det, None)


def test_world_round_trip_and_motion_rotation():
    pose = make_pose(10.0, -5.0, np.pi / 2)
    frame = _frame(pose, [[1.0, 2.0, 0.5, 4.0, 2.0, 1.5, 0.0]], [1], speed=np.array([[3.0, 0.0]]))
    w = detections_in_world(frame)
    np.testing.assert_allclose(w.boxes[0, :3], [8.0, -4.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(w.boxes[0, 6], np.pi / 2)
    np.testing.assert_allclose(w.speed[0], [0.0, 3.0], atol=1e-12)
    out = tracks_table(frame, np.array(["a"], object), w.types, w.boxes, w.scores, w.speed,
                       w.speed * 0)
    np.testing.assert_allclose(out.boxes, frame.detections.boxes, atol=1e-12)
    np.testing.assert_allclose(out.speed, [[3.0, 0.0]], atol=1e-12)
    assert out.object_ids.tolist() == ["a"] and out.scores.dtype == np.float32


def test_valid_detections_drops_bad_rows():
    boxes = np.array([[1, 1, 1, 4, 2, 1.5, 0], [np.nan, 1, 1, 4, 2, 1.5, 0],
                      [1, 1, 1, 4, 2, 1.5, 0], [1, 1, 1, 4, 2, 1.5, 0], [1, 1, 1, 0, 2, 1.5, 0]])
    frame = _frame(np.eye(4), boxes, [1, 1, 3, 0, 2])
    assert valid_detections(frame.detections).tolist() == [True, False, False, False, False]
    assert detections_in_world(frame).index.tolist() == [0]


def test_frame_order():
    frame = _frame(np.eye(4), np.zeros((0, 7)), [], ts=500)
    check_frame_order(None, frame)
    check_frame_order(499, frame)
    with pytest.raises(InputError, match="strictly increasing"):
        check_frame_order(500, frame)


def test_registry():
    assert TRACKERS["stt"] == "sttrack.tracking.stt:STTTracker"
    assert {"kf", "state-head", "stt"} <= set(TRACKERS)
    with pytest.raises(InputError, match="unknown tracker"):
        build_tracker("nope")


def test_sparse_giou_matches_geometry_module():
    from sttrack.geometry.iou import giou_3d
    from sttrack.tracking.association import giou_3d_pairs, giou_cost

    rng = np.random.default_rng(4)
    a = np.column_stack([rng.uniform(-5, 5, (30, 2)), rng.uniform(0, 1, 30),
                         rng.uniform(0.5, 5, (30, 3)), rng.uniform(-np.pi, np.pi, 30)])
    b = a[rng.permutation(30)[:20]] + rng.normal(scale=0.5, size=(20, 7)) * [1, 1, 0.2, 0, 0, 0, 0.3]
    ref = giou_3d(a, b)
    ii, jj = np.nonzero(np.ones_like(ref, bool))
    np.testing.assert_allclose(giou_3d_pairs(a, b, ii, jj), ref[ii, jj], atol=1e-9)
    ta, tb = np.ones(30, np.int8), np.ones(20, np.int8)
    for gmin in (-1.0, -0.6, -0.3, -0.1, 0.2):
        cost = giou_cost(a, b, ta, tb, np.full(30, 4.0), np.full(30, gmin))
        near = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1]) <= 4.0
        admissible = near & (ref >= gmin)
        # every admissible pair gets its exact cost; pairs left at inf are never admissible
        np.testing.assert_allclose(cost[admissible], 1.0 - ref[admissible], atol=1e-9)
        assert not (np.isinf(cost) & admissible).any()


def test_world_helpers_match_transforms_with_roll_and_pitch():
    from scipy.spatial.transform import Rotation

    from sttrack.geometry.transforms import inverse_pose, rotate_vectors_2d, transform_boxes

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("zyx", [2.5, 0.03, -0.02]).as_matrix()
    pose[:3, 3] = [100.0, -40.0, 3.0]
    rng = np.random.default_rng(2)
    boxes = np.column_stack([rng.uniform(-50, 50, (6, 3)), rng.uniform(1, 4, (6, 3)),
                             rng.uniform(-np.pi, np.pi, 6)])
    speed = rng.normal(size=(6, 2))
    frame = _frame(pose, boxes, [1] * 6, speed=speed)
    w = detections_in_world(frame)
    np.testing.assert_allclose(w.boxes, transform_boxes(pose, boxes), atol=1e-9)
    np.testing.assert_allclose(w.speed, rotate_vectors_2d(pose, speed), atol=1e-12)
    out = tracks_table(frame, np.array(list("abcdef"), object), w.types, w.boxes, w.scores,
                       w.speed, w.speed)
    inv = inverse_pose(pose)
    np.testing.assert_allclose(out.boxes, transform_boxes(inv, w.boxes), atol=1e-9)
    np.testing.assert_allclose(out.speed, rotate_vectors_2d(inv, w.speed), atol=1e-12)
    assert (out.boxes[:, 6] >= -np.pi).all() and (out.boxes[:, 6] < np.pi).all()
