"""The detector's fused passes give the bits of the numpy expressions they replace.

``detector._detected_rows`` computes the detected boxes, score logits, motion estimates and
appearance noise levels of the detected rows with two numba passes around numpy's transcendental
functions, reading the dense grids at the rows; ``_start_probs`` and ``_gait_phase`` compute the
dense episode start probabilities and the gait phase. The references below are the numpy code they
replaced, verbatim (commit 1812491); both run on random grids with the edge cases of the real
inputs (no points, fully hidden and fully visible objects, partial views at the clip limits, flips,
static and exactly-threshold speeds, headings near +-pi).
"""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.simulate.config import DetectorProfile
from sttrack.data.simulate.detector import (
    _detected_rows,
    _frame_score_order,
    _gait_phase,
    _np_clip,
    _np_max,
    _np_min,
    _pairwise_sum,
    _start_probs,
    _unit,
    _unit32,
)
from sttrack.geometry.transforms import wrap_angle


def _rotate(h, lon, lat):
    c, s = np.cos(h), np.sin(h)
    return lon * c - lat * s, lon * s + lat * c


def _numpy_rows(p, flat, a_idx, cls, n, box, dense, size_bias_obj, white):
    """The numpy expressions of ``detector.detect`` before the fused passes (commit 1812491)."""
    frames, n_obj = dense["visibility"].shape
    cls_obj = np.zeros(n_obj, np.int64)
    cls_obj[a_idx] = cls

    def at(d):
        return d.reshape(frames * n_obj, *d.shape[2:])[flat]

    # _partial_and_gait's dense fraction and amplitude, and the rows' gathers
    frac = np.clip(np.asarray(p.partial_frac_sigma)[cls_obj][None, :] * dense["frac_latent"],
                   -0.6, 0.6)
    speed_dense = np.linalg.norm(dense["speed"], axis=2)
    amp_dense = np.where(cls_obj == 1, p.gait_amplitude_m, 0.0)[None, :] * np.clip(
        speed_dense / 0.5, 0.0, 1.0)
    vis, dtheta = at(dense["visibility"]), at(dense["dtheta"])
    cut = np.where(at(dense["partial"]), at(frac), 0.0)
    amp, phase = at(amp_dense), at(dense["phase"])
    bias_lon, bias_lat, bias_head = at(dense["bias_lon"]), at(dense["bias_lat"]), at(dense["bias_head"])
    flipped, size_bias = at(dense["flipped"]), size_bias_obj[a_idx]
    score_latent, gt_speed, gt_accel = at(dense["score_latent"]), at(dense["speed"]), at(dense["accel"])
    mo = [at(mm) for mm in dense["motion"]]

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


def _random_grid(rng: np.random.Generator, frames: int, n_obj: int, p: DetectorProfile) -> list:
    """Dense grids and a set of detected rows (with the edge cases of the real inputs)."""
    cls_obj = rng.integers(0, 3, n_obj)
    shape = (frames, n_obj)
    points = (np.floor(rng.exponential(80.0, shape)) * (rng.uniform(size=shape) > 0.1)).astype(
        np.int32)
    vis = np.clip(rng.uniform(-0.3, 1.3, shape), 0.0, 1.0)
    speed = rng.normal(0.0, 6.0, (*shape, 2)) * rng.choice([1.0, 0.0, 1e-3, 0.05], (*shape, 1),
                                                           p=[0.6, 0.15, 0.1, 0.15])
    speed[rng.uniform(size=shape) < 0.05] = [p.static_speed_mps, 0.0]  # |v| == the threshold
    dense = {
        "visibility": vis,
        "dtheta": rng.normal(0.0, 0.02, shape) * (vis < 1.0),
        "partial": rng.uniform(size=shape) < 0.3,
        "frac_latent": rng.standard_normal(shape) * rng.choice([1.0, 10.0], shape, p=[0.9, 0.1]),
        "phase": rng.uniform(0.0, 400.0, shape),
        "speed": speed,
        "accel": rng.normal(0.0, 2.0, (*shape, 2)),
        "bias_lon": rng.standard_normal(shape),
        "bias_lat": rng.standard_normal(shape),
        "bias_head": rng.standard_normal(shape),
        "flipped": rng.uniform(size=shape) < 0.1,
        "score_latent": rng.standard_normal(shape),
        "motion": [rng.standard_normal(shape) for _ in range(4)],
    }
    boxes = np.empty((*shape, 7))
    boxes[..., 0:2] = rng.uniform(-80.0, 80.0, (*shape, 2)) * rng.choice([1.0, 0.0], (*shape, 2),
                                                                         p=[0.97, 0.03])
    boxes[..., 3] = rng.uniform(0.3, 18.0, n_obj)
    boxes[..., 4] = rng.uniform(0.3, 3.0, n_obj)
    boxes[..., 5] = rng.uniform(0.8, 4.0, n_obj)
    boxes[..., 2] = 0.5 * boxes[..., 5]
    boxes[..., 6] = np.where(rng.uniform(size=shape) < 0.9, rng.uniform(-np.pi, np.pi, shape),
                             rng.choice([np.pi - 1e-9, -np.pi, 0.0], shape))
    t_idx, a_idx = np.nonzero(rng.uniform(size=shape) < 0.6)
    flat = t_idx * n_obj + a_idx
    cls = cls_obj[a_idx]
    n = points[t_idx, a_idx].astype(np.float64)
    box = boxes.reshape(-1, 7)[flat]
    size_bias = rng.normal(0.0, 0.05, (n_obj, 3))
    white = rng.standard_normal((len(flat), 8)) * rng.choice([1.0, 40.0], (len(flat), 1),
                                                             p=[0.98, 0.02])
    return [flat, a_idx, cls, n, box, dense, size_bias, white], points, cls_obj


@pytest.mark.parametrize("profile", ["strong", "weak"])
@pytest.mark.parametrize(("frames", "n_obj"), [(1, 1), (3, 4), (60, 140)])
def test_detected_rows_are_the_numpy_expressions_bit_for_bit(profile, frames, n_obj):
    p = DetectorProfile.named(profile)
    rng = np.random.default_rng(frames * n_obj + (0 if profile == "strong" else 1))
    args, _, _ = _random_grid(rng, frames, n_obj, p)
    got = _detected_rows(p, *args)
    want = _numpy_rows(p, *args)
    for name, a, b in zip(("boxes", "score_logit", "speed", "accel", "sig_f"), got, want,
                          strict=True):
        assert a.shape == b.shape, name
        assert a.dtype == b.dtype, name
        assert a.tobytes() == b.tobytes(), (name, int((a != b).sum()))


def test_detected_rows_inputs_cover_the_edge_cases():
    """The random rows reach the branches that differ: clips, static rows, flips, zero points."""
    p = DetectorProfile.named("strong")
    args, _, cls_obj = _random_grid(np.random.default_rng(8400), 60, 140, p)
    flat, _, cls, n, box, dense, _, _ = args
    speed = np.linalg.norm(dense["speed"].reshape(-1, 2)[flat], axis=1)
    frac = np.asarray(p.partial_frac_sigma)[cls] * dense["frac_latent"].reshape(-1)[flat]
    vis = dense["visibility"].reshape(-1)[flat]
    assert (n == 0).any() and (vis == 0).any() and (vis == 1).any()
    assert (np.abs(frac) > 0.6).any() and dense["partial"].reshape(-1)[flat].any()
    assert (speed == p.static_speed_mps).any() and (speed < p.static_speed_mps).any()
    assert ((speed > 0) & (speed < 0.5) & (cls == 1)).any()  # the gait amplitude's ramp
    assert dense["flipped"].reshape(-1)[flat].any() and (box[:, 0] == 0).any()


@pytest.mark.parametrize("profile", ["strong", "weak"])
def test_start_probs_and_gait_phase_are_the_numpy_expressions(profile):
    p = DetectorProfile.named(profile)
    args, points, cls_obj = _random_grid(np.random.default_rng(77), 60, 140, p)
    dense = args[5]
    vis = dense["visibility"]
    n_dense = points.astype(np.float64)
    flip_want = np.clip(np.asarray(p.flip_start_prob)[cls_obj][None, :]
                        * (1.0 + p.flip_points_ref / (n_dense + 1.0)), 0.0, 0.5)
    partial_want = np.clip(np.asarray(p.partial_start_prob)[cls_obj][None, :] * (
        1.0 + p.partial_points_ref / (n_dense + 1.0) + 3.0 * (1.0 - vis)), 0.0, 0.5)
    flip, partial = _start_probs(points, vis, cls_obj.astype(np.int64),
                                 np.asarray(p.flip_start_prob, np.float64), p.flip_points_ref,
                                 np.asarray(p.partial_start_prob, np.float64),
                                 p.partial_points_ref)
    assert flip.tobytes() == flip_want.tobytes()
    assert partial.tobytes() == partial_want.tobytes()
    assert (partial_want == 0.5).any() and (flip_want < 0.5).any()
    speed = dense["speed"]
    phase0 = np.random.default_rng(3).uniform(0.0, 4.0 * np.pi, speed.shape[1])
    hz = np.minimum(p.gait_hz_per_mps * np.linalg.norm(speed, axis=2), 2.2)
    phase_want = phase0[None, :] + np.cumsum(2.0 * np.pi * hz * 0.1, axis=0)
    phase = _gait_phase(speed, phase0, p.gait_hz_per_mps, 0.1)
    assert phase.tobytes() == phase_want.tobytes()
    assert (hz == 2.2).any() and (hz < 2.2).any()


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


def test_scalar_max_min_clip_are_numpys_on_signed_zeros_nan_and_inf():
    vals = [0.0, -0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 0.5, 0.1, 1e-300]
    for a in vals:
        for b in vals:
            for ours, theirs in ((_np_max, np.maximum), (_np_min, np.minimum)):
                want = theirs(np.full(64, a), np.full(64, b))[0]  # the array loop (SIMD)
                assert np.float64(ours(a, b)).tobytes() == want.tobytes(), (ours, a, b)
                assert np.float64(ours(a, b)).tobytes() == np.float64(theirs(a, b)).tobytes()
            if b != b:
                continue
            for hi in (0.5, 0.0, -0.0, np.inf):
                if hi < b:
                    continue
                want = np.clip(np.full(64, a), b, hi)[0]
                assert np.float64(_np_clip(a, b, hi)).tobytes() == want.tobytes(), (a, b, hi)
