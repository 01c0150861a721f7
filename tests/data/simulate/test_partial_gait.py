"""The detector's partial-view episodes and pedestrian gait (detector._partial_and_gait, detect)."""

from __future__ import annotations

import numpy as np

from sttrack.data.simulate import DetectorProfile
from sttrack.data.simulate.detector import SOURCE_TRUE, ObjectGrid, detect


def _grid(cls: int, frames: int, speed_mps: float) -> ObjectGrid:
    """One object 20 m ahead, heading +x, moving along x at ``speed_mps``, always well visible."""
    t = np.arange(frames) * 0.1
    size = (4.5, 2.0, 1.6) if cls == 0 else (0.7, 0.7, 1.8)
    boxes = np.zeros((frames, 1, 7))
    boxes[:, 0, 0] = 20.0 + speed_mps * t
    boxes[:, 0, 2] = 0.5 * size[2]
    boxes[:, 0, 3:6] = size
    speed = np.zeros((frames, 1, 2))
    speed[:, 0, 0] = speed_mps
    return ObjectGrid(boxes=boxes, speed=speed, accel=np.zeros((frames, 1, 2)),
                      labelled=np.ones((frames, 1), bool), points=np.full((frames, 1), 2000),
                      visibility=np.ones((frames, 1)), dtheta=np.zeros((frames, 1)),
                      cls=np.array([cls]), object_ids=np.array(["a"], dtype=object))


def _quiet(**changes) -> DetectorProfile:
    """The strong profile with every box error off, always detected, no false positives."""
    p = DetectorProfile.named("strong")
    zero3 = (0.0, 0.0, 0.0)
    quiet = dict(detect_p_max=(1.0, 1.0, 1.0), detect_points_50=(1.0, 1.0, 1.0),
                     miss_latent_sigma=0.0, center_bias_sigma_m=zero3, center_white_sigma_m=zero3,
                     size_bias_sigma_frac=zero3, size_white_sigma_frac=zero3,
                     heading_bias_sigma_rad=zero3, heading_white_sigma_rad=zero3,
                     flip_start_prob=zero3, clutter_per_frame=0.0, ghost_births_per_frame=0.0,
                     split_start_prob=0.0, duplicate_prob=zero3, partial_start_prob=zero3,
                     gait_amplitude_m=0.0, occlusion_bias_frac=0.0, occlusion_lateral_gain=0.0,
                     occlusion_shrink_frac=0.0)
    return p.replace(**{**quiet, **changes})


def _true(det):
    keep = det.source == SOURCE_TRUE
    order = np.argsort(det.frame[keep], kind="stable")
    return det.boxes[keep][order]


def test_partial_views_shrink_the_box_toward_one_end():
    frames = 400
    grid = _grid(0, frames, 0.0)
    det = _true(detect(np.random.default_rng(0), grid,
                       _quiet(partial_start_prob=(0.05, 0.0, 0.0)), np.tile(np.eye(4), (frames, 1, 1)),
                       75.0))
    cut = 1.0 - det[:, 3] / 4.5
    dx = det[:, 0] - 20.0
    partial = cut > 1e-9
    assert 0.1 < partial.mean() < 0.9                     # episodes come and go
    assert np.all(cut >= 0) and cut.max() <= 0.6 + 1e-9
    # the centre moves by half the cut length toward the seen end (either end)
    np.testing.assert_allclose(np.abs(dx[partial]), 0.5 * cut[partial] * 4.5, atol=1e-9)
    np.testing.assert_allclose(dx[~partial], 0.0, atol=1e-9)
    assert (dx[partial] > 0).any() and (dx[partial] < 0).any()
    # the cut varies slowly within an episode: the centre jumps at its start, then drifts
    inside = partial[1:] & partial[:-1]
    starts = partial[1:] & ~partial[:-1]
    assert starts.sum() >= 5
    assert np.abs(np.diff(cut))[inside].mean() < 0.5 * cut[1:][starts].mean()


def test_walking_pedestrians_centre_oscillates_at_the_step_frequency():
    frames, v = 300, 1.4
    grid = _grid(1, frames, v)
    det = _true(detect(np.random.default_rng(1), grid, _quiet(gait_amplitude_m=0.1),
                       np.tile(np.eye(4), (frames, 1, 1)), 75.0))
    lon = det[:, 0] - grid.boxes[:, 0, 0]
    lat = det[:, 1]
    assert np.abs(lon).max() <= 0.1 + 1e-9 and np.abs(lat).max() <= 0.05 + 1e-9
    assert np.abs(lon).max() > 0.09
    spectrum = np.abs(np.fft.rfft(lon - lon.mean()))
    freq = np.fft.rfftfreq(frames, 0.1)
    assert abs(freq[np.argmax(spectrum)] - 1.3 * v) < 0.05
    # a standing pedestrian does not sway
    still = _true(detect(np.random.default_rng(1), _grid(1, frames, 0.0), _quiet(gait_amplitude_m=0.1),
                         np.tile(np.eye(4), (frames, 1, 1)), 75.0))
    np.testing.assert_allclose(still[:, 0], 20.0, atol=1e-12)
