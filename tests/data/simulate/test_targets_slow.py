"""The issue-2 targets at full size (20 segments x 200 frames, a seed no other test uses)."""

from __future__ import annotations

import pytest

from sttrack.data.simulate import SimConfig, scene_seed, simulate_segment
from sttrack.data.stats import stats_of_segments

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def full():
    out = {}
    for profile in ("strong", "weak"):
        cfg = SimConfig.for_profile(profile)
        out[profile] = stats_of_segments(simulate_segment(f"t{i}", scene_seed(4242, i), cfg)
                                         for i in range(20))
    return out


def test_ground_truth_targets(full):
    veh = full["strong"]["classes"]["vehicle"]["gt"]
    ped = full["strong"]["classes"]["pedestrian"]["gt"]
    assert veh["boxes_per_frame"] >= 30
    assert ped["boxes_per_frame"] >= 10
    assert 0.40 <= veh["static_fraction"] <= 0.70
    assert veh["moving_speed_mps"]["p90"] >= 8.0
    assert veh["moving_accel_above_0.5_fraction"] >= 0.15
    assert veh["fd_speed_error_median_mps"] < 0.05
    assert ped["fd_speed_error_median_mps"] < 0.05


def test_strong_detector_targets(full):
    s = full["strong"]
    for cls in ("vehicle", "pedestrian"):
        det = s["classes"][cls]["detector"]
        assert det["recall_by_range"]["0-30m"]["level1"] >= 0.9
        assert det["center_error_lag1_autocorr"] >= 0.3
        emb = det["embedding_cosine"]
        assert emb["same_object"] > emb["different_objects"] + 0.3
        rec = [det["recall_by_range"][k]["all"] for k in ("0-30m", "30-50m", "50-75m")]
        err = [det["center_error_m"][k] for k in ("0-30m", "30-50m", "50-75m")]
        assert rec[0] > rec[1] > rec[2] and err[0] < err[1] < err[2]
    assert 0.60 <= s["overall"]["recall_level2"] <= 0.85


def test_strong_false_share(full):
    assert 0.02 <= full["strong"]["overall"]["false_fraction_score_0.5"] <= 0.25


def test_weak_is_clearly_worse(full):
    s, w = full["strong"], full["weak"]
    assert w["overall"]["recall_level2"] < s["overall"]["recall_level2"] - 0.02
    for cls in ("vehicle", "pedestrian"):
        for key in ("0-30m", "30-50m", "50-75m"):
            assert (w["classes"][cls]["detector"]["center_error_m"][key]
                    > 1.1 * s["classes"][cls]["detector"]["center_error_m"][key])
