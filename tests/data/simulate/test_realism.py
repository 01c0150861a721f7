"""Fast statistical tests of the simulator on a few short segments (issue 2 targets, loosened
for 3 x 80 frames; the full-size measurements are in docs/simulator.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.stats import stats_of_segments


@pytest.fixture(scope="module")
def strong(strong_segments):
    return stats_of_segments(strong_segments)


@pytest.fixture(scope="module")
def weak(weak_segments):
    return stats_of_segments(weak_segments)


def test_scene_content(strong):
    veh = strong["classes"]["vehicle"]["gt"]
    ped = strong["classes"]["pedestrian"]["gt"]
    assert veh["boxes_per_frame"] >= 25
    assert ped["boxes_per_frame"] >= 8
    assert 0.3 <= veh["static_fraction"] <= 0.8
    assert veh["moving_speed_mps"]["p90"] >= 7.0
    assert veh["moving_accel_above_0.5_fraction"] >= 0.15


@pytest.mark.parametrize("cls", ["vehicle", "pedestrian"])
def test_labels_are_exact_derivatives(strong, cls):
    gt = strong["classes"][cls]["gt"]
    assert gt["fd_speed_error_median_mps"] < 0.05
    assert gt["fd_accel_error_median_mps2"] < 0.1


@pytest.mark.parametrize("cls", ["vehicle", "pedestrian"])
def test_recall_falls_with_range(strong, cls):
    by_range = strong["classes"][cls]["detector"]["recall_by_range"]
    r = [by_range[k]["all"] for k in ("0-30m", "30-50m", "50-75m")]
    assert r[0] > r[1] > r[2]
    assert by_range["0-30m"]["level1"] >= 0.8


@pytest.mark.parametrize("cls", ["vehicle", "pedestrian"])
def test_errors_grow_with_range_and_are_correlated(strong, cls):
    det = strong["classes"][cls]["detector"]
    err = det["center_error_m"]
    assert err["0-30m"] < err["30-50m"] < err["50-75m"]
    assert det["center_error_lag1_autocorr"] >= 0.3


def test_weak_profile_is_worse(strong, weak):
    for cls in ("vehicle", "pedestrian"):
        s, w = strong["classes"][cls]["detector"], weak["classes"][cls]["detector"]
        assert w["recall_level2"] < s["recall_level2"] - 0.02
        # compare per range bin (the weak detector misses more of the far, hard objects)
        for key in ("0-30m", "30-50m", "50-75m"):
            assert w["center_error_m"][key] > 1.1 * s["center_error_m"][key]
    assert weak["overall"]["recall_level2"] < strong["overall"]["recall_level2"]


def test_overall_recall_and_false_share(strong):
    assert 0.55 <= strong["overall"]["recall_level2"] <= 0.9
    assert 0.02 <= strong["overall"]["false_fraction_score_0.5"] <= 0.3


def test_scores_rank_box_quality(strong):
    table = strong["classes"]["vehicle"]["detector"]["score_vs_iou"]
    low = [r["mean_iou"] for r in table[:4] if r["count"] > 20]
    high = [r["mean_iou"] for r in table[-2:] if r["count"] > 20]
    assert min(high) > max(low) + 0.2


def test_detector_motion_estimates(strong):
    det = strong["classes"]["vehicle"]["detector"]
    assert det["velocity_error_mps"]["static"] < 0.1
    assert det["velocity_error_mps"]["moving"] > 3 * det["velocity_error_mps"]["static"]
    assert det["accel_error_mps2"]["static"] < det["accel_error_mps2"]["moving"]


@pytest.mark.parametrize("cls", ["vehicle", "pedestrian"])
def test_embeddings_identify_objects(strong, cls):
    emb = strong["classes"][cls]["detector"]["embedding_cosine"]
    assert emb["same_object"] > emb["different_objects"] + 0.3


def test_flips_happen_but_rarely(strong):
    rate = strong["classes"]["vehicle"]["detector"]["heading_flip_rate"]
    assert 0.001 < rate < 0.1


def test_diagnostic_columns(strong_segments):
    for seg in strong_segments:
        det, lab = seg.detections, seg.labels
        ids = det.extra["sim_object_id"].astype(str)
        fp = det.extra["sim_false_positive"].astype(bool)
        np.testing.assert_array_equal(fp, ids == "")
        src = det.extra["sim_source"]
        assert {0, 2}.issubset(set(np.unique(src)))  # true detections and clutter
        # duplicates carry their object's id and are not flagged as false positives
        assert not fp[src == 4].any() and (ids[src == 4] != "").all()
        assert set(ids[~fp]) <= set(lab.object_ids)
        assert np.all((det.scores >= 0) & (det.scores <= 1))
        np.testing.assert_allclose(np.linalg.norm(det.features, axis=1), 1.0, atol=1e-5)
        assert np.all(np.hypot(det.boxes[:, 0], det.boxes[:, 1]) <= 75.0)
        # ghosts persist: the same ghost appears in several frames (not checked by id: none)
        assert np.all(lab.num_lidar_points >= 0)
        assert (lab.num_lidar_points == 0).any()  # fully occluded objects are labelled
        assert np.all(lab.difficulty == 0)


def test_all_error_sources_occur(strong_segments):
    sources = set()
    for seg in strong_segments:
        sources |= set(np.unique(seg.detections.extra["sim_source"]).tolist())
    assert {0, 2, 3, 4} <= sources  # true, clutter, ghosts, duplicates


def test_ghosts_persist_in_the_world(strong_segments):
    # a ghost stays at a fixed world position for several frames (unlike clutter)
    persistent = 0
    for seg in strong_segments:
        det = seg.detections
        for src, want in ((3, "ghost"), (2, "clutter")):
            m = det.extra["sim_source"] == src
            frame = np.searchsorted(seg.timestamps_micros, det.timestamps_micros[m])
            pose = seg.world_from_vehicle[frame]
            xy = np.einsum("nij,nj->ni", pose[:, :2, :2], det.boxes[m, :2]) + pose[:, :2, 3]
            d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
            next_frame = frame[None, :] == frame[:, None] + 1
            repeats = (next_frame & (d < 0.5)).any(axis=1).mean() if m.sum() else 0.0
            if want == "ghost":
                assert repeats > 0.5
                persistent += 1
            else:
                assert repeats < 0.05
    assert persistent == len(strong_segments)


def test_every_frame_has_objects_and_labels_in_range(strong_segments):
    for seg in strong_segments:
        counts = np.bincount(np.searchsorted(seg.timestamps_micros, seg.labels.timestamps_micros),
                             minlength=len(seg))
        assert counts.min() > 10
        assert np.all(np.hypot(seg.labels.boxes[:, 0], seg.labels.boxes[:, 1]) <= 75.0)
        np.testing.assert_array_less(0, seg.labels.boxes[:, 3:6])
