"""The detector's fused row passes give the bits of the numpy expressions they replace.

``detector._detected_rows`` computes the detected boxes, score logits, motion estimates and
appearance noise levels of the detected rows with two numba passes around numpy's transcendental
functions. The reference below is the numpy code it replaced, verbatim; both run on random rows
with the edge cases of the real inputs (no points, fully hidden and fully visible objects, partial
views at the clip limits, flips, static and exactly-threshold speeds, headings near +-pi).
"""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.simulate.config import DetectorProfile
from sttrack.data.simulate.detector import (
    _detected_rows,
    _frame_score_order,
    _pairwise_sum,
    _unit,
    _unit32,
)
from sttrack.geometry.transforms import wrap_angle


def _rotate(h, lon, lat):
    c, s = np.cos(h), np.sin(h)
    return lon * c - lat * s, lon * s + lat * c


def _numpy_rows(p, cls, n, box, vis, dtheta, cut, amp, phase, bias_lon, bias_lat, bias_head,
                flipped, size_bias, white, score_latent, gt_speed, gt_accel, mo):
    """The numpy expressions of ``detector.detect`` before the fused passes (commit 1812491)."""

    def per_class(values):
        return np.asarray(values, np.float64)[cls]

    x, y = box[:, 0], box[:, 1]
    length, width, height, heading = box[:, 3], box[:, 4], box[:, 5], box[:, 6]
    r = np.hypot(x, y)
    occ = 1.0 - vis
    g = (1.0 + r / p.error_range_scale_m) * (1.0 + np.sqrt(p.error_points_ref / (n + 1.0)))
    sb, sw = per_class(p.center_bias_sigma_m), per_class(p.center_white_sigma_m)
    e_lon = g * per_class(p.longitudinal_factor) * (sb * bias_lon + sw * white[:, 0])
    e_lat = g * (sb * bias_lat + sw * white[:, 1])
    ex, ey = _rotate(heading, e_lon, e_lat)
    theta = np.arctan2(y, x)
    ct, st = np.cos(theta), np.sin(theta)
    extent = 0.5 * (np.abs(length * np.cos(heading - theta)) + np.abs(width * np.sin(heading - theta)))
    toward = p.occlusion_bias_frac * occ * extent
    side = p.occlusion_lateral_gain * r * dtheta
    shift = 0.5 * cut * length + amp * np.sin(phase)
    gx, gy = _rotate(heading, shift, 0.5 * amp * np.sin(0.5 * phase))
    cx = x + ex + gx - toward * ct - side * st
    cy = y + ey + gy - toward * st + side * ct
    factor = 1.0 + size_bias + white[:, 2:5] * per_class(p.size_white_sigma_frac)[:, None]
    shrink = p.occlusion_shrink_frac * occ
    det_l = np.maximum(length * factor[:, 0] * (1.0 - shrink) * (1.0 - np.abs(cut)), 0.1 * length)
    det_w = np.maximum(width * factor[:, 1] * (1.0 - shrink), 0.1 * width)
    det_h = np.maximum(height * factor[:, 2] * (1.0 - 0.3 * shrink), 0.1 * height)
    det_z = 0.5 * det_h + 0.03 * g * white[:, 5]
    h_err = g * (per_class(p.heading_bias_sigma_rad) * bias_head
                 + per_class(p.heading_white_sigma_rad) * white[:, 6])
    det_heading = wrap_angle(heading + h_err + np.pi * flipped)
    dx, dy = cx - x, cy - y
    ch, sh = np.cos(heading), np.sin(heading)
    d_lon = dx * ch + dy * sh
    d_lat = -dx * sh + dy * ch
    o_l = np.clip(np.minimum(0.5 * length, d_lon + 0.5 * det_l)
                  - np.maximum(-0.5 * length, d_lon - 0.5 * det_l), 0.0, None)
    o_w = np.clip(np.minimum(0.5 * width, d_lat + 0.5 * det_w)
                  - np.maximum(-0.5 * width, d_lat - 0.5 * det_w), 0.0, None)
    o_h = np.clip(np.minimum(height, det_z + 0.5 * det_h) - np.maximum(0.0, det_z - 0.5 * det_h),
                  0.0, None)
    h_mod = np.abs(wrap_angle(2.0 * h_err) / 2.0)
    inter = o_l * o_w * o_h * np.clip(1.0 - 1.2 * h_mod, 0.0, 1.0)
    iou = inter / np.maximum(length * width * height + det_l * det_w * det_h - inter, 1e-9)
    score_logit = (per_class(p.score_bias) + p.score_iou_gain * (iou - 0.7)
                   + p.score_points_gain * np.log1p(n) / np.log(1000.0)
                   + p.score_sigma * (0.6 * score_latent + 0.8 * white[:, 7]))
    speed = np.linalg.norm(gt_speed, axis=1)
    static = speed < p.static_speed_mps
    range_factor = 1.0 + r / 100.0
    sig_v = np.where(static, p.velocity_sigma_static_mps,
                     p.velocity_sigma_moving_mps + p.velocity_sigma_per_speed * speed) * range_factor
    sig_a = np.where(static, p.accel_sigma_static_mps2,
                     p.accel_sigma_moving_mps2 * (1.0 + 0.03 * speed)) * range_factor
    vx_e, vy_e = _rotate(heading, sig_v * mo[0], 0.7 * sig_v * mo[1])
    ax_e, ay_e = _rotate(heading, sig_a * mo[2], 0.7 * sig_a * mo[3])
    det_speed = gt_speed + np.stack([vx_e, vy_e], axis=1)
    det_accel = p.accel_gain * gt_accel + np.stack([ax_e, ay_e], axis=1)
    sig_f = p.feature_sigma + p.feature_occlusion_sigma * occ + p.feature_range_sigma * r / 75.0
    boxes = np.stack([cx, cy, det_z, det_l, det_w, det_h, det_heading], axis=1)
    return boxes, score_logit, det_speed, det_accel, sig_f


def _random_rows(rng: np.random.Generator, m: int, p: DetectorProfile) -> list:
    cls = rng.integers(0, 3, m)
    n = np.floor(rng.exponential(80.0, m)) * (rng.uniform(size=m) > 0.1)
    box = np.empty((m, 7))
    box[:, 0:2] = rng.uniform(-80.0, 80.0, (m, 2)) * rng.choice([1.0, 0.0], (m, 2), p=[0.97, 0.03])
    box[:, 3] = rng.uniform(0.3, 18.0, m)
    box[:, 4] = rng.uniform(0.3, 3.0, m)
    box[:, 5] = rng.uniform(0.8, 4.0, m)
    box[:, 2] = 0.5 * box[:, 5]
    box[:, 6] = rng.choice([rng.uniform(-np.pi, np.pi), np.pi - 1e-9, -np.pi, 0.0], m,
                           p=[0.9, 0.04, 0.03, 0.03])
    box[:, 6] = np.where(rng.uniform(size=m) < 0.9, rng.uniform(-np.pi, np.pi, m), box[:, 6])
    vis = np.clip(rng.uniform(-0.3, 1.3, m), 0.0, 1.0)
    dtheta = rng.normal(0.0, 0.02, m) * (vis < 1.0)
    cut = np.clip(rng.normal(0.0, 0.4, m), -0.6, 0.6) * (rng.uniform(size=m) < 0.3)
    amp = np.where(cls == 1, 0.06, 0.0) * np.clip(rng.uniform(-0.5, 2.0, m), 0.0, 1.0)
    phase = rng.uniform(0.0, 400.0, m)
    normals = rng.standard_normal((5, m))
    flipped = rng.uniform(size=m) < 0.1
    size_bias = rng.normal(0.0, 0.05, (m, 3))
    white = rng.standard_normal((m, 8)) * rng.choice([1.0, 40.0], (m, 1), p=[0.98, 0.02])
    gt_speed = rng.normal(0.0, 6.0, (m, 2)) * rng.choice([1.0, 0.0, 1e-3], (m, 1), p=[0.6, 0.2, 0.2])
    # exactly at the static threshold: |v| == static_speed_mps
    at_threshold = rng.uniform(size=m) < 0.05
    gt_speed[at_threshold] = [p.static_speed_mps, 0.0]
    gt_accel = rng.normal(0.0, 2.0, (m, 2))
    mo = [rng.standard_normal(m) for _ in range(4)]
    return [cls, n, box, vis, dtheta, cut, amp, phase, normals[0], normals[1], normals[2], flipped,
            size_bias, white, normals[3], gt_speed, gt_accel, mo]


@pytest.mark.parametrize("profile", ["strong", "weak"])
@pytest.mark.parametrize("m", [0, 1, 7, 5000])
def test_detected_rows_are_the_numpy_expressions_bit_for_bit(profile, m):
    p = DetectorProfile.named(profile)
    rng = np.random.default_rng(m + (0 if profile == "strong" else 1))
    args = _random_rows(rng, m, p)
    got = _detected_rows(p, *args)
    want = _numpy_rows(p, *args)
    for name, a, b in zip(("boxes", "score_logit", "speed", "accel", "sig_f"), got, want,
                          strict=True):
        assert a.shape == b.shape, name
        assert a.dtype == b.dtype, name
        assert a.tobytes() == b.tobytes(), (name, int((a != b).sum()))


def test_detected_rows_inputs_cover_the_edge_cases():
    """The random rows reach the branches that differ: clips at 0, static rows, flips, zero points."""
    p = DetectorProfile.named("strong")
    args = _random_rows(np.random.default_rng(5000), 5000, p)
    cls, n, box, vis, _, cut, amp, *_ = args
    gt_speed = args[15]
    speed = np.linalg.norm(gt_speed, axis=1)
    assert (n == 0).any() and (vis == 0).any() and (vis == 1).any()
    assert (np.abs(cut) == 0.6).any() and (cut == 0).any() and (amp > 0).any()
    assert (speed == p.static_speed_mps).any() and (speed < p.static_speed_mps).any()
    assert args[11].any() and (box[:, 0] == 0).any()


@pytest.mark.parametrize("dim", [1, 3, 7, 8, 9, 16, 17, 31, 128, 129])
def test_unit32_is_numpys_unit_then_float32(dim):
    rng = np.random.default_rng(dim)
    v = rng.standard_normal((3000, dim)) * rng.choice([1.0, 1e-12, 1e4, 0.0], (3000, 1),
                                                      p=[0.85, 0.05, 0.05, 0.05])
    v[5, 0] = np.nan  # one NaN: numpy divides the whole row by a NaN norm
    rows = rng.permutation(3000)[:2500]
    want = _unit(v).astype(np.float32)[rows]
    assert _unit32(v, rows).tobytes() == want.tobytes()
    # the float64 norm itself (the float32 cast would hide most last-ulp differences)
    norms = np.linalg.norm(v, axis=-1)
    if dim <= 128:
        got = np.sqrt([_pairwise_sum(row * row, dim) for row in v])
        assert got.tobytes() == norms.tobytes()


def test_frame_score_order_is_the_lexsort():
    rng = np.random.default_rng(21)
    frame = np.concatenate([np.sort(rng.integers(0, 200, 4000)), rng.integers(0, 200, 600)])
    scores = (1.0 / (1.0 + np.exp(-rng.normal(0.0, 4.0, len(frame))))).astype(np.float32)
    scores[::40] = scores[1::40]  # ties keep row order
    scores[::97], scores[::89] = 0.0, 1.0
    want = np.lexsort((-scores, frame))
    assert np.array_equal(_frame_score_order(frame, scores), want)
    scores[7] = np.nan  # not a packed key: the lexsort itself
    assert np.array_equal(_frame_score_order(frame, scores), np.lexsort((-scores, frame)))
    empty = np.zeros(0, np.int64)
    assert len(_frame_score_order(empty, np.zeros(0, np.float32))) == 0
