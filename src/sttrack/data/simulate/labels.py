"""WOD-like labels: annotated boxes and motion derived from them (DESIGN §6, issue 11 item 5).

WOD's boxes are drawn by people and its ``speed_*`` / ``accel_*`` are derived offline from those
labelled tracks, so they are close to, but not, the physical truth. This module models that.

**Annotation error.** A labelled box is the true box plus a small, temporally smooth error:

- centre: ``e(t) = sigma_c * g(t)`` per world axis, where ``g`` is white noise convolved with a
  Gaussian kernel of standard deviation ``error_corr_s`` and scaled to unit variance (a smooth
  stationary process with autocorrelation ``exp(-tau^2 / (4 error_corr_s^2))``);
- heading: the same kind of process with ``sigma_h``;
- size: one relative error per track and dimension, ``(l, w, h) * (1 + sigma_s n)`` (the box
  bottom stays on the ground).

The error is drawn on the whole frame grid of the segment, so it is continuous across the gaps of
a track. Since ``g`` is smooth, its derivatives are small: ``e'`` has a standard deviation of
``sigma_c / (sqrt(2) error_corr_s)`` per axis and ``e''`` of ``sqrt(3) sigma_c / (2 error_corr_s^2)``.

**Derived motion.** An offline labelling pipeline differentiates the labelled track with a
non-causal smoother. Per object, over the frames it is labelled, every labelled frame ``f`` gets a
local quadratic least-squares fit (LOESS) of its world-frame labelled centres ``p(f + j) - p(f) ~
c0 + c1 tau + c2 tau^2`` (``tau = j dt``) over the labelled frames ``|j| <= W`` with tricube
weights ``(1 - (|j| / (W + 1))^3)^3``; the labelled velocity is ``c1`` (from a fit with
``W = speed_window_s / dt``) and the labelled acceleration ``2 c2`` (from a fit with ``W =
accel_window_s / dt``), both rotated into the vehicle frame of ``f``. Near a track's ends and gaps
the window simply holds fewer frames (the fit becomes one-sided); with only two frames in the
window the fit is linear (acceleration 0), with one the motion is 0 (a box seen once has no
derivative).
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from sttrack.data.simulate.config import LabelModel

_KERNEL_HALF_WIDTH = 4.0
"""Half-width of the truncated Gaussian kernel, in kernel standard deviations."""


@dataclasses.dataclass(frozen=True)
class LabelledGrid:
    """Labels of one segment on the dense frames x objects grid.

    Attributes:
        boxes: (T, A, 7) labelled boxes in the vehicle frame of each frame (the true boxes where
            the object is not labelled).
        speed: (T, A, 2) labelled ground-relative velocity in the vehicle frame (0 where not kept).
        accel: (T, A, 2) labelled ground-relative acceleration in the vehicle frame.
        kept: (T, A) bool: a label row exists (labelled in range and its labelled centre within
            ``range_m``).
    """

    boxes: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    kept: np.ndarray


def _fast_length(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= n (a fast FFT length)."""
    best = 1 << max(n - 1, 0).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            m = p35
            while m < n:
                m *= 2
            best = min(best, m)
            p35 *= 3
        p5 *= 5
    return best


def smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], corr_frames: float) -> np.ndarray:
    """Unit-variance stationary Gaussian-smoothed white noise along axis 0.

    White noise convolved with a Gaussian kernel of standard deviation ``s = corr_frames``
    (truncated at 4 s, normalised to unit variance): autocorrelation ``exp(-k^2 / (4 s^2))``.

    Args:
        rng: random stream.
        shape: (T, ...) output shape.
        corr_frames: standard deviation of the Gaussian kernel, in frames (> 0).

    Returns:
        (T, ...) array; every entry has variance 1 (the noise is drawn beyond both ends, so there
        is no edge effect).
    """
    half = int(np.ceil(_KERNEL_HALF_WIDTH * corr_frames))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / corr_frames) ** 2)
    k /= np.sqrt(np.sum(k * k))
    frames = shape[0]
    white = rng.standard_normal((frames + 2 * half, *shape[1:]))
    n = _fast_length(frames + 4 * half + 1)  # linear, not circular, convolution
    # the transforms run along a contiguous axis (the same 1-D transforms, about 2x faster)
    rows = np.ascontiguousarray(white.reshape(len(white), -1).T)
    full = np.fft.irfft(np.fft.rfft(rows, n=n, axis=1) * np.fft.rfft(k, n=n), n=n, axis=1)
    return np.ascontiguousarray(full[:, 2 * half: 2 * half + frames].T).reshape(shape)


@numba.njit(cache=True)
def _local_quadratic(xy: np.ndarray, valid: np.ndarray, dt: float, half_v: int,
                     half_a: int) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (window ``half_v``) and acceleration (``half_a``) of local quadratic fits."""
    frames, n_obj = valid.shape
    vel = np.zeros((frames, n_obj, 2))
    acc = np.zeros((frames, n_obj, 2))
    half = max(half_v, half_a)
    m = np.zeros((2, 11))  # per window: s0..s4, rx0..rx2, ry0..ry2
    cnt = np.zeros(2, np.int64)
    # the tricube weight of every offset |j| in each window, and tau = j dt, computed once
    weights = np.zeros((2, half + 1))
    for k in range(2):
        h = half_v if k == 0 else half_a
        for aj in range(h + 1):
            u = aj / (h + 1.0)
            weights[k, aj] = (1.0 - u * u * u) ** 3
    taus = np.empty(2 * half + 1)
    for j in range(-half, half + 1):
        taus[j + half] = j * dt
    for n in range(n_obj):
        for f in range(frames):
            if not valid[f, n]:
                continue
            m[:] = 0.0
            cnt[:] = 0
            for j in range(max(-half, -f), min(half, frames - 1 - f) + 1):
                g = f + j
                if not valid[g, n]:
                    continue
                tau = taus[j + half]
                dx = xy[g, n, 0] - xy[f, n, 0]
                dy = xy[g, n, 1] - xy[f, n, 1]
                for k in range(2):
                    h = half_v if k == 0 else half_a
                    if abs(j) > h:
                        continue
                    w = weights[k, abs(j)]
                    wt = w * tau
                    wt2 = wt * tau
                    m[k, 0] += w
                    m[k, 1] += wt
                    m[k, 2] += wt2
                    m[k, 3] += wt2 * tau
                    m[k, 4] += wt2 * tau * tau
                    m[k, 5] += w * dx
                    m[k, 6] += wt * dx
                    m[k, 7] += wt2 * dx
                    m[k, 8] += w * dy
                    m[k, 9] += wt * dy
                    m[k, 10] += wt2 * dy
                    cnt[k] += 1
            for k in range(2):
                s0, s1, s2, s3, s4 = m[k, 0], m[k, 1], m[k, 2], m[k, 3], m[k, 4]
                if cnt[k] >= 3:
                    # inverse of the symmetric normal matrix [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]]
                    c00 = s2 * s4 - s3 * s3
                    c01 = s2 * s3 - s1 * s4
                    c02 = s1 * s3 - s2 * s2
                    c11 = s0 * s4 - s2 * s2
                    c12 = s1 * s2 - s0 * s3
                    c22 = s0 * s2 - s1 * s1
                    det = s0 * c00 + s1 * c01 + s2 * c02
                    for d in range(2):
                        r0, r1, r2 = m[k, 5 + 3 * d], m[k, 6 + 3 * d], m[k, 7 + 3 * d]
                        if k == 0:
                            vel[f, n, d] = (c01 * r0 + c11 * r1 + c12 * r2) / det
                        else:
                            acc[f, n, d] = 2.0 * (c02 * r0 + c12 * r1 + c22 * r2) / det
                elif cnt[k] == 2 and k == 0:
                    det = s0 * s2 - s1 * s1
                    for d in range(2):
                        vel[f, n, d] = (s0 * m[k, 6 + 3 * d] - s1 * m[k, 5 + 3 * d]) / det
    return vel, acc


def local_quadratic_motion(xy: np.ndarray, valid: np.ndarray, dt_s: float, speed_half_window: int,
                           accel_half_window: int) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration of per-object local quadratic fits (module docstring).

    Args:
        xy: (T, A, 2) positions (world frame) on the frames x objects grid.
        valid: (T, A) bool: the frames where each object has a position.
        dt_s: time between frames.
        speed_half_window: W >= 1 of the fits that give the velocity ``c1``.
        accel_half_window: W >= 1 of the fits that give the acceleration ``2 c2``.

    Returns:
        (T, A, 2) velocities and (T, A, 2) accelerations; 0 where ``valid`` is false.
    """
    if speed_half_window < 1 or accel_half_window < 1:
        raise ValueError("the half windows must be >= 1 frame")
    return _local_quadratic(np.ascontiguousarray(xy, np.float64),  # type: ignore[no-any-return]
                            np.ascontiguousarray(valid, np.bool_), float(dt_s),
                            int(speed_half_window), int(accel_half_window))


@numba.njit(cache=True)
def _annotate(boxes: np.ndarray, labelled: np.ndarray, poses: np.ndarray, noise: np.ndarray,
              size_scale: np.ndarray, center_sigma: float, heading_sigma: float,
              range_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labelled boxes, the mask of kept rows and the world-frame labelled centres."""
    frames, n_obj = labelled.shape
    out = boxes.copy()
    kept = np.zeros((frames, n_obj), np.bool_)
    xy_world = np.zeros((frames, n_obj, 2))
    for t in range(frames):
        r00, r01, r10, r11 = poses[t, 0, 0], poses[t, 0, 1], poses[t, 1, 0], poses[t, 1, 1]
        tx, ty = poses[t, 0, 3], poses[t, 1, 3]
        for a in range(n_obj):
            if not labelled[t, a]:
                continue
            x, y = boxes[t, a, 0], boxes[t, a, 1]
            # the annotation error is smooth in the world frame
            xw = r00 * x + r01 * y + tx + center_sigma * noise[t, a, 0]
            yw = r10 * x + r11 * y + ty + center_sigma * noise[t, a, 1]
            xy_world[t, a, 0], xy_world[t, a, 1] = xw, yw
            lx = r00 * (xw - tx) + r10 * (yw - ty)
            ly = r01 * (xw - tx) + r11 * (yw - ty)
            out[t, a, 0], out[t, a, 1] = lx, ly
            for d in range(3):
                out[t, a, 3 + d] = boxes[t, a, 3 + d] * size_scale[a, d]
            out[t, a, 2] = boxes[t, a, 2] + 0.5 * (out[t, a, 5] - boxes[t, a, 5])
            h = (boxes[t, a, 6] + heading_sigma * noise[t, a, 2] + math.pi) % (2.0 * math.pi) - math.pi
            out[t, a, 6] = h - 2.0 * math.pi if h >= math.pi else h
            kept[t, a] = lx * lx + ly * ly <= range_m * range_m
    return out, kept, xy_world


@numba.njit(cache=True)
def _to_vehicle(vec: np.ndarray, valid: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(T, A, 2) world-frame vectors rotated into the vehicle frame of each frame (0 elsewhere)."""
    frames, n_obj = valid.shape
    out = np.zeros((frames, n_obj, 2))
    for t in range(frames):
        r00, r01, r10, r11 = poses[t, 0, 0], poses[t, 0, 1], poses[t, 1, 0], poses[t, 1, 1]
        for a in range(n_obj):
            if valid[t, a]:
                out[t, a, 0] = r00 * vec[t, a, 0] + r10 * vec[t, a, 1]
                out[t, a, 1] = r01 * vec[t, a, 0] + r11 * vec[t, a, 1]
    return out


def window_frames(window_s: float, dt_s: float) -> int:
    """The half-width W in frames of a smoothing window of ``window_s`` seconds (at least 1)."""
    return max(1, int(round(window_s / dt_s)))


def label_objects(rng: np.random.Generator, boxes: np.ndarray, labelled: np.ndarray,
                  world_from_vehicle: np.ndarray, dt_s: float, model: LabelModel,
                  range_m: float) -> LabelledGrid:
    """Labels the true boxes of one segment (annotation error, then derived motion).

    Args:
        rng: the labels' own random stream (the world, sensor and detector streams are untouched).
        boxes: (T, A, 7) true boxes in the vehicle frame of each frame.
        labelled: (T, A) bool: the object is within range at that frame.
        world_from_vehicle: (T, 4, 4) ego poses.
        dt_s: time between frames.
        model: annotation error and smoothing settings.
        range_m: label rows whose labelled centre lies beyond this BEV range are dropped.

    Returns:
        The labelled boxes and motion on the grid, with the mask of label rows.
    """
    frames, n_obj = labelled.shape
    # the error process only where an object is ever labelled (the rest never shows)
    cols = np.flatnonzero(labelled.any(axis=0))
    noise = np.zeros((frames, n_obj, 3))
    noise[:, cols] = smooth_noise(rng, (frames, len(cols), 3), model.error_corr_s / dt_s)
    size_scale = np.maximum(1.0 + model.size_sigma_frac * rng.standard_normal((n_obj, 3)), 0.5)

    poses = np.ascontiguousarray(world_from_vehicle, np.float64)
    out, kept, xy_world = _annotate(np.ascontiguousarray(boxes, np.float64),
                                    np.ascontiguousarray(labelled, np.bool_), poses, noise,
                                    size_scale, float(model.center_sigma_m),
                                    float(model.heading_sigma_rad), float(range_m))
    v, a = local_quadratic_motion(xy_world, kept, dt_s, window_frames(model.speed_window_s, dt_s),
                                  window_frames(model.accel_window_s, dt_s))
    speed, accel = _to_vehicle(v, kept, poses), _to_vehicle(a, kept, poses)
    return LabelledGrid(boxes=out, speed=speed, accel=accel, kept=kept)
