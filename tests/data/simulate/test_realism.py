"""Fast statistical tests of the simulator on a few short segments (issue 2 targets, loosened
for 3 x 80 frames; the full-size measurements are in docs/simulator.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.simulate import SimConfig, scene_seed, simulate_segment
from sttrack.data.simulate.config import LabelModel
from sttrack.data.stats import stats_of_segments


@pytest.fixture(scope="module")
def strong(strong_segments):
    return stats_of_segments(strong_segments)


@pytest.fixture(scope="module")
def exact_segments():
    """The scenes of ``strong_segments`` without annotation error: the labelled boxes are the
    true track (``sim_true_*`` is the true motion either way)."""
    cfg = SimConfig.for_profile("strong", frames=80).replace(
        labels=LabelModel(center_sigma_m=0.0, heading_sigma_rad=0.0, size_sigma_frac=0.0))
    return [simulate_segment(f"t{i}", scene_seed(7, i), cfg) for i in range(3)]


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


def _true_track_errors(segments, type_value):
    """Per-step errors of the true motion against the true track (world frame, consecutive
    frames of one object): ``|(p1 - p0) / dt - (v0 + v1) / 2|`` (the trapezoid rule, exact for
    piecewise-linear velocity) and how far ``(v1 - v0) / dt`` lies outside the ball around
    ``(a0 + a1) / 2`` of radius ``|a1 - a0| / 2`` (it lies inside for piecewise-constant or
    piecewise-linear acceleration, whichever end of a step the recorded one belongs to)."""
    e_v, e_a = [], []
    for seg in segments:
        lab = seg.labels
        frame = np.searchsorted(seg.timestamps_micros, lab.timestamps_micros)
        pose = seg.world_from_vehicle[frame]
        xy = np.einsum("nij,nj->ni", pose[:, :2, :2], lab.boxes[:, :2]) + pose[:, :2, 3]
        tv = np.stack([lab.extra["sim_true_speed_x"], lab.extra["sim_true_speed_y"]], 1)
        ta = np.stack([lab.extra["sim_true_accel_x"], lab.extra["sim_true_accel_y"]], 1)
        v = np.einsum("nij,nj->ni", pose[:, :2, :2], tv)
        a = np.einsum("nij,nj->ni", pose[:, :2, :2], ta)
        ids = lab.object_ids.astype(str)
        o = np.lexsort((frame, ids))
        nxt = (ids[o][1:] == ids[o][:-1]) & (frame[o][1:] == frame[o][:-1] + 1)
        nxt &= lab.types[o][:-1] == type_value
        p, q = o[:-1][nxt], o[1:][nxt]
        dt = ((seg.timestamps_micros[frame[q]] - seg.timestamps_micros[frame[p]]) * 1e-6)[:, None]
        e_v.append(np.linalg.norm((xy[q] - xy[p]) / dt - 0.5 * (v[p] + v[q]), axis=1))
        ball = np.linalg.norm((v[q] - v[p]) / dt - 0.5 * (a[p] + a[q]), axis=1)
        e_a.append(np.maximum(0.0, ball - 0.5 * np.linalg.norm(a[q] - a[p], axis=1)))
    return np.concatenate(e_v), np.concatenate(e_a)


@pytest.mark.parametrize("type_value", [
    pytest.param(1, id="vehicle"),
    pytest.param(2, id="pedestrian"),
    pytest.param(4, id="cyclist"),
])
def test_true_motion_is_the_exact_derivative_of_the_true_track(exact_segments, type_value):
    # the maximum, not a median: one speed snap in thousands of frames is a defect; smooth
    # motion integrated exactly stays far below these bounds (arcs and jerk: < 0.015 m/s)
    e_v, e_a = _true_track_errors(exact_segments, type_value)
    assert len(e_v) > 300
    assert e_v.max() < 0.05
    assert e_a.max() < 0.5


@pytest.mark.parametrize("cls", ["vehicle", "pedestrian"])
def test_labels_follow_the_label_model(strong, cls):
    gt = strong["classes"][cls]["gt"]
    # issue 11 item 5: close to, but not, the truth, for static and moving objects
    for part in ("all", "static", "moving"):
        assert 0.005 <= gt["label_speed_error_mps"][part] <= 0.05, part
        assert 0.01 <= gt["label_accel_error_mps2"][part] <= 0.10, part
    # derived from the labelled boxes: the 1 s central difference of the labelled centres agrees
    # with the labelled speed, and the smooth annotation error keeps the 0.2 s one close too
    assert gt["fd_1s_speed_error_median_mps"] < 0.1
    assert gt["fd_speed_error_median_mps"] < 0.05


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


# --- issue 11's targets at full size (slow): 12 x 200 frames of a seed no other test or tuning uses


@pytest.fixture(scope="module")
def full_v2():
    cfg = SimConfig.for_profile("strong")
    return stats_of_segments(simulate_segment(f"v{i}", scene_seed(11011, i), cfg) for i in range(12))


@pytest.mark.slow
def test_full_headings_off_the_ego_axes(full_v2):
    veh = full_v2["classes"]["vehicle"]["gt"]
    assert veh["moving_above_1_heading_off_axis_10deg_fraction"] >= 0.20
    assert veh["heading_off_axis_10deg_fraction"] >= 0.15


@pytest.mark.slow
def test_full_ego_turns(full_v2):
    assert full_v2["overall"]["ego_yaw_change_30deg_fraction"] >= 0.25


@pytest.mark.slow
def test_full_turning_traffic(full_v2):
    veh = full_v2["classes"]["vehicle"]["gt"]
    assert veh["moving_above_1_turning_0.15_fraction"] >= 0.05
    assert veh["moving_above_1_lateral_accel_1_fraction"] >= 0.03


@pytest.mark.slow
def test_full_pedestrians_accelerate(full_v2):
    ped = full_v2["classes"]["pedestrian"]["gt"]
    assert ped["moving_above_0.2_accel_above_0.3_fraction"] >= 0.15


@pytest.mark.slow
@pytest.mark.parametrize("cls", ["vehicle", "pedestrian", "cyclist"])
def test_full_labels(full_v2, cls):
    gt = full_v2["classes"][cls]["gt"]
    for part in ("all", "static", "moving"):
        assert 0.005 <= gt["label_speed_error_mps"][part] <= 0.05, part
        assert 0.01 <= gt["label_accel_error_mps2"][part] <= 0.10, part
    assert gt["fd_1s_speed_error_median_mps"] < 0.1
