"""The simulated 3D detector: realistic, temporally correlated errors (DESIGN §6).

Works on the dense ``(T, A)`` grid of frames x objects of one segment. With ``g(r, n) =
(1 + r / r_s) (1 + sqrt(n_ref / (n + 1)))`` the error scale at range ``r`` with ``n`` points:

- detection: ``p = sigmoid(logit(p_max sigmoid((ln n - ln n50) / w)) + sigma_m M_t)``, ``M_t`` an
  AR(1) latent per object, so misses come in runs and recall falls with range and occlusion;
- centre: ``g * (sigma_b B_t + sigma_w W_t)`` in the object frame (longitudinal x factor), ``B_t``
  a slowly drifting AR(1) bias per object, ``W_t`` white; plus, under partial occlusion, a pull
  toward the sensor (the visible faces) and toward the visible side (azimuth centroid offset);
- partial views: Markov episodes (likelier under occlusion and with few points) in which the box
  covers only part of the object: it shrinks along the object's length and its centre jumps
  toward the seen end, by a fraction of the length that drifts slowly during the episode — the
  abrupt centre steps that make finite-difference motion estimates fail, while the detector's own
  velocity does not;
- gait: the centre of a walking pedestrian oscillates along its heading at the step frequency
  (and sideways at half of it), as limbs move the point cloud's extent;
- size: per-object multiplicative bias + white noise, shrunk under occlusion;
- heading: correlated + white noise, and 180-degree flip episodes (Markov; likelier with few
  points);
- score: ``sigmoid(b + k_iou (IoU - 0.7) + k_n ln(1 + n) / ln 1000 + noise)`` with the IoU of the
  box against its ground truth (axis-aligned in the object frame, reduced by heading error), so
  scores rank boxes by quality;
- false positives: white clutter (Poisson per frame) and persistent ghosts (fixed world position,
  lifetime of a few to tens of frames, own appearance);
- split detections of long vehicles (front and back halves, Markov episodes), and duplicate
  boxes (a displaced, lower-scored second box of an object, as when NMS fails);
- appearance: a per-object latent unit vector (a class prototype + individual part) observed with
  noise that grows with occlusion and range; false positives get unrelated vectors;
- motion: the detector's velocity / acceleration estimates, ground truth plus AR(1) errors that
  are tiny for static objects and grow with speed (acceleration also shrunk toward 0).
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from sttrack.data.simulate.config import CLASS_TYPES, DetectorProfile
from sttrack.data.simulate.world import vehicle_sizes
from sttrack.geometry.transforms import inverse_pose, wrap_angle

SOURCE_TRUE, SOURCE_SPLIT, SOURCE_CLUTTER, SOURCE_GHOST, SOURCE_DUPLICATE = 0, 1, 2, 3, 4
"""Values of the ``sim_source`` diagnostic column."""

_PROTOTYPE_SEED = 20240607  # class prototypes of the embedding space are shared by all segments


@dataclasses.dataclass(frozen=True)
class ObjectGrid:
    """Ground truth of one segment on the dense frames x objects grid.

    Attributes:
        boxes: (T, A, 7) boxes in the vehicle frame of each frame.
        speed: (T, A, 2) ground-relative velocity in the vehicle frame.
        accel: (T, A, 2) ground-relative acceleration in the vehicle frame.
        labelled: (T, A) bool: the object is within range (a label row exists).
        points: (T, A) lidar points.
        visibility: (T, A) visible fraction.
        dtheta: (T, A) azimuth offset of the visible part (rad).
        cls: (A,) class index into :data:`CLASS_TYPES`.
        object_ids: (A,) object array of str.
    """

    boxes: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    labelled: np.ndarray
    points: np.ndarray
    visibility: np.ndarray
    dtheta: np.ndarray
    cls: np.ndarray
    object_ids: np.ndarray


@dataclasses.dataclass(frozen=True)
class Detections:
    """Detector output of one segment, struct-of-arrays, sorted by frame then score.

    Attributes:
        frame: (R,) frame index. boxes: (R, 7). types: (R,) int8. scores: (R,) float32.
        speed: (R, 2). accel: (R, 2). features: (R, F) float32.
        object_ids: (R,) source gt id ("" for false positives). source: (R,) int8 ``SOURCE_*``.
    """

    frame: np.ndarray
    boxes: np.ndarray
    types: np.ndarray
    scores: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    features: np.ndarray
    object_ids: np.ndarray
    source: np.ndarray


def ar1(rng: np.random.Generator, shape: tuple[int, ...], corr_frames: float) -> np.ndarray:
    """Stationary unit-variance AR(1) processes along axis 0: ``x_t = rho x_{t-1} + sqrt(1 - rho^2) e_t``.

    Args:
        rng: random stream.
        shape: (T, ...) output shape.
        corr_frames: correlation time; ``rho = exp(-1 / corr_frames)``.
    """
    rho = float(np.exp(-1.0 / corr_frames))
    eps = rng.standard_normal(shape)
    zi = rho * rng.standard_normal((1, *shape[1:]))
    flat = eps.reshape(len(eps), -1)
    return _ar1_filter(flat, zi.reshape(-1), float(np.sqrt(1.0 - rho * rho)), rho).reshape(shape)


@numba.njit(cache=True)
def _ar1_filter(eps: np.ndarray, zi: np.ndarray, b0: float, rho: float) -> np.ndarray:
    """``scipy.signal.lfilter([b0], [1, -rho], eps, axis=0, zi=zi)``, bit for bit, row by row.

    The transposed direct form II of a first-order filter: ``y_t = z + b0 x_t``, then ``z = x_t
    b1 - y_t a1`` with ``b1 = 0`` and ``a1 = -rho`` (the same operations in the same order).
    """
    frames, n = eps.shape
    out = np.empty((frames, n))
    z = zi.copy()
    b1 = 0.0
    a1 = -rho
    for t in range(frames):
        for i in range(n):
            x = eps[t, i]
            y = z[i] + b0 * x
            out[t, i] = y
            z[i] = x * b1 - y * a1
    return out


@numba.njit(cache=True)
def _episodes(start_prob: np.ndarray, end_prob: float, u: np.ndarray) -> np.ndarray:
    frames, n = start_prob.shape
    out = np.zeros((frames, n), dtype=np.bool_)
    for i in range(n):
        p0 = start_prob[0, i]
        on = u[0, i] < p0 / (p0 + end_prob)
        out[0, i] = on
        for t in range(1, frames):
            on = u[t, i] >= end_prob if on else u[t, i] < start_prob[t, i]
            out[t, i] = on
    return out


def episodes(rng: np.random.Generator, start_prob: np.ndarray, mean_frames: float) -> np.ndarray:
    """Two-state Markov episodes (T, A) bool with per-frame start probability and mean length."""
    return _episodes(np.ascontiguousarray(start_prob, np.float64), 1.0 / max(mean_frames, 1.0),
                     rng.uniform(size=start_prob.shape))


@numba.njit(cache=True)
def _observe(latent: np.ndarray, obj: np.ndarray, sigma: np.ndarray, z: np.ndarray,
             scale: float) -> np.ndarray:
    """(R, F) ``latent[obj] + sigma[:, None] * z / scale`` in one pass (numpy's operation order)."""
    rows, dim = z.shape
    out = np.empty((rows, dim))
    for r in range(rows):
        o = obj[r]
        for d in range(dim):
            out[r, d] = latent[o, d] + sigma[r] * z[r, d] / scale
    return out


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-7, 1.0 - 1e-7)
    return np.log(p / (1.0 - p))


def class_prototypes(dim: int) -> np.ndarray:
    """(3, F) unit class prototypes of the embedding space, identical for every segment."""
    proto = np.random.default_rng(_PROTOTYPE_SEED).standard_normal((3, max(dim, 1)))[:, :dim]
    return proto / np.maximum(np.linalg.norm(proto, axis=1, keepdims=True), 1e-9)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _class_sizes(rng: np.random.Generator, cls: np.ndarray) -> np.ndarray:
    """(N, 3) plausible sizes for false positives of the given classes."""
    n = len(cls)
    veh = np.stack(vehicle_sizes(rng, n, 0.05), axis=1)
    ped = np.stack([rng.uniform(0.45, 1.0, n), rng.uniform(0.45, 0.9, n),
                    rng.uniform(1.4, 1.95, n)], axis=1)
    cyc = np.stack([rng.uniform(1.5, 1.95, n), rng.uniform(0.5, 0.85, n),
                    rng.uniform(1.5, 1.85, n)], axis=1)
    return np.where((cls == 0)[:, None], veh, np.where((cls == 1)[:, None], ped, cyc))


def _rotate(h: np.ndarray, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(h), np.sin(h)
    return lon * c - lat * s, lon * s + lat * c


def detect(rng: np.random.Generator, grid: ObjectGrid, profile: DetectorProfile,
           world_from_vehicle: np.ndarray, range_m: float, dt_s: float = 0.1) -> Detections:
    """Simulates the detector on one segment.

    Time-correlated latents (AR(1) processes, Markov episodes) live on the dense ``(T, A)`` grid;
    everything else is computed only on the rows that can be detected.

    Args:
        rng: the detector's random stream.
        grid: ground truth on the frames x objects grid.
        profile: noise levels.
        world_from_vehicle: (T, 4, 4) ego poses (ghosts are fixed in the world).
        range_m: detections beyond this range are dropped.
        dt_s: time between frames (the gait oscillation's clock).

    Returns:
        The detections.
    """
    p = profile
    frames, n_obj = grid.labelled.shape
    shape = (frames, n_obj)
    cls_obj = grid.cls
    dim = p.feature_dim
    proto = class_prototypes(dim)

    # --- which objects are detected (rows with points; the latent is correlated in time)
    t_idx, a_idx = np.nonzero(grid.labelled & (grid.points > 0))
    cls = cls_obj[a_idx]

    def per_class(values: tuple[float, ...]) -> np.ndarray:
        return np.asarray(values, np.float64)[cls]

    n = grid.points[t_idx, a_idx].astype(np.float64)
    p_base = per_class(p.detect_p_max) * _sigmoid(
        (np.log(n + 0.5) - np.log(per_class(p.detect_points_50))) / p.detect_points_width)
    latent_miss = ar1(rng, shape, p.miss_corr_frames)[t_idx, a_idx]
    p_det = _sigmoid(_logit(p_base) + p.miss_latent_sigma * latent_miss)
    hit = rng.uniform(size=len(t_idx)) < p_det

    # dense latents, drawn for every object so that the streams do not depend on detections
    bias_lon, bias_lat, bias_head = (ar1(rng, shape, p.bias_corr_frames) for _ in range(3))
    score_latent = ar1(rng, shape, 5.0)
    motion = [ar1(rng, shape, p.motion_corr_frames) for _ in range(4)]
    n_dense = grid.points.astype(np.float64)
    flip_start = np.clip(np.asarray(p.flip_start_prob)[cls_obj][None, :]
                         * (1.0 + p.flip_points_ref / (n_dense + 1.0)), 0.0, 0.5)
    flipped_dense = episodes(rng, flip_start, p.flip_mean_frames)
    size_bias = rng.standard_normal((n_obj, 3)) * np.asarray(p.size_bias_sigma_frac)[cls_obj][:, None]
    latent_app = _unit(0.45 * proto[cls_obj] + 0.89 * _unit(rng.standard_normal((n_obj, dim))))
    split_ok_obj = (cls_obj == 0) & (grid.boxes[0, :, 3] > p.split_min_length_m)
    split_dense = episodes(rng, np.broadcast_to(np.where(split_ok_obj, p.split_start_prob, 0.0),
                                                shape), p.split_mean_frames)
    partial_dense, partial_frac, gait_amp, gait_phase = _partial_and_gait(rng, grid, p, dt_s)

    t_idx, a_idx, cls, n = t_idx[hit], a_idx[hit], cls[hit], n[hit]
    flat = t_idx * n_obj + a_idx  # rows of the dense grid, gathered flat (the same values)

    def at(dense: np.ndarray) -> np.ndarray:
        return dense.reshape(frames * n_obj, *dense.shape[2:])[flat]

    m = len(t_idx)
    box = at(grid.boxes)
    x, y = box[:, 0], box[:, 1]
    length, width, height, heading = box[:, 3], box[:, 4], box[:, 5], box[:, 6]
    r = np.hypot(x, y)
    vis = at(grid.visibility)
    occ = 1.0 - vis

    # --- box errors
    g = (1.0 + r / p.error_range_scale_m) * (1.0 + np.sqrt(p.error_points_ref / (n + 1.0)))
    sb, sw = per_class(p.center_bias_sigma_m), per_class(p.center_white_sigma_m)
    white = rng.standard_normal((m, 8))
    e_lon = g * per_class(p.longitudinal_factor) * (sb * at(bias_lon) + sw * white[:, 0])
    e_lat = g * (sb * at(bias_lat) + sw * white[:, 1])
    ex, ey = _rotate(heading, e_lon, e_lat)
    theta = np.arctan2(y, x)
    ct, st = np.cos(theta), np.sin(theta)
    extent = 0.5 * (np.abs(length * np.cos(heading - theta)) + np.abs(width * np.sin(heading - theta)))
    toward = p.occlusion_bias_frac * occ * extent
    side = p.occlusion_lateral_gain * r * at(grid.dtheta)
    # partial view: the box covers the seen part (length shrunk by |f|), centred toward its end
    cut = np.where(at(partial_dense), at(partial_frac), 0.0)
    amp, phase = at(gait_amp), at(gait_phase)
    shift = 0.5 * cut * length + amp * np.sin(phase)
    gx, gy = _rotate(heading, shift, 0.5 * amp * np.sin(0.5 * phase))
    cx = x + ex + gx - toward * ct - side * st
    cy = y + ey + gy - toward * st + side * ct

    factor = 1.0 + size_bias[a_idx] + white[:, 2:5] * per_class(p.size_white_sigma_frac)[:, None]
    shrink = p.occlusion_shrink_frac * occ
    det_l = np.maximum(length * factor[:, 0] * (1.0 - shrink) * (1.0 - np.abs(cut)), 0.1 * length)
    det_w = np.maximum(width * factor[:, 1] * (1.0 - shrink), 0.1 * width)
    det_h = np.maximum(height * factor[:, 2] * (1.0 - 0.3 * shrink), 0.1 * height)
    det_z = 0.5 * det_h + 0.03 * g * white[:, 5]

    h_err = g * (per_class(p.heading_bias_sigma_rad) * at(bias_head)
                 + per_class(p.heading_white_sigma_rad) * white[:, 6])
    det_heading = wrap_angle(heading + h_err + np.pi * at(flipped_dense))

    # --- score from box quality (IoU against the ground truth, axis-aligned in its frame)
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
                   + p.score_sigma * (0.6 * at(score_latent) + 0.8 * white[:, 7]))

    # --- motion estimates
    gt_speed = at(grid.speed)
    gt_accel = at(grid.accel)
    speed = np.linalg.norm(gt_speed, axis=1)
    static = speed < p.static_speed_mps
    range_factor = 1.0 + r / 100.0
    sig_v = np.where(static, p.velocity_sigma_static_mps,
                     p.velocity_sigma_moving_mps + p.velocity_sigma_per_speed * speed) * range_factor
    sig_a = np.where(static, p.accel_sigma_static_mps2,
                     p.accel_sigma_moving_mps2 * (1.0 + 0.03 * speed)) * range_factor
    mo = [at(mm) for mm in motion]
    vx_e, vy_e = _rotate(heading, sig_v * mo[0], 0.7 * sig_v * mo[1])
    ax_e, ay_e = _rotate(heading, sig_a * mo[2], 0.7 * sig_a * mo[3])
    det_speed = gt_speed + np.stack([vx_e, vy_e], axis=1)
    det_accel = p.accel_gain * gt_accel + np.stack([ax_e, ay_e], axis=1)

    # --- types (cyclists confused with pedestrians)
    det_cls = cls.copy()
    det_cls[(cls == 2) & (rng.uniform(size=m) < p.cyclist_as_pedestrian_prob)] = 1

    # --- appearance
    sig_f = p.feature_sigma + p.feature_occlusion_sigma * occ + p.feature_range_sigma * r / 75.0
    feats = _observe(latent_app, a_idx, sig_f, rng.standard_normal((m, dim)),
                     float(np.sqrt(max(dim, 1))))

    boxes = np.stack([cx, cy, det_z, det_l, det_w, det_h, det_heading], axis=1)
    split = at(split_dense)
    keep = ~split
    out_boxes = [boxes[keep]]
    out_frame = [t_idx[keep]]
    out_cls = [det_cls[keep]]
    out_logit = [score_logit[keep]]
    out_speed = [det_speed[keep]]
    out_accel = [det_accel[keep]]
    out_feat = [feats[keep]]
    out_ids = [grid.object_ids[a_idx[keep]]]
    out_src = [np.full(int(keep.sum()), SOURCE_TRUE, np.int8)]

    dup = keep & (rng.uniform(size=m) < per_class(p.duplicate_prob))
    k = int(dup.sum())
    if k:
        base = boxes[dup].copy()
        lon, lat = rng.normal(0.0, 0.25, k) * base[:, 3], rng.normal(0.0, 0.3, k) * base[:, 4]
        sx, sy = _rotate(base[:, 6], lon, lat)
        base[:, 0] += sx
        base[:, 1] += sy
        base[:, 3:6] *= np.exp(rng.normal(0.0, 0.08, (k, 3)))
        base[:, 2] = 0.5 * base[:, 5]
        base[:, 6] += rng.normal(0.0, 0.1, k)
        out_boxes.append(base)
        out_frame.append(t_idx[dup])
        out_cls.append(det_cls[dup])
        out_logit.append(score_logit[dup] - 1.5 + 0.5 * rng.standard_normal(k))
        out_speed.append(det_speed[dup] + rng.normal(0.0, 0.2, (k, 2)))
        out_accel.append(det_accel[dup])
        noise = rng.standard_normal((k, dim)) / np.sqrt(max(dim, 1))
        out_feat.append(latent_app[a_idx[dup]] + (sig_f[dup] + 0.3)[:, None] * noise)
        out_ids.append(grid.object_ids[a_idx[dup]])
        out_src.append(np.full(k, SOURCE_DUPLICATE, np.int8))

    k = int(split.sum())
    if k:
        frac = rng.uniform(0.35, 0.65, k)
        base = boxes[split]
        u = np.stack([np.cos(base[:, 6]), np.sin(base[:, 6])], axis=1)
        front, back = base.copy(), base.copy()
        front[:, 3] = base[:, 3] * frac
        back[:, 3] = base[:, 3] * (1.0 - frac)
        front[:, :2] += u * (0.5 * base[:, 3] * (1.0 - frac))[:, None]
        back[:, :2] -= u * (0.5 * base[:, 3] * frac)[:, None]
        for half in (front, back):
            out_boxes.append(half)
            out_frame.append(t_idx[split])
            out_cls.append(det_cls[split])
            out_logit.append(score_logit[split] - 0.8 + 0.3 * rng.standard_normal(k))
            out_speed.append(det_speed[split])
            out_accel.append(det_accel[split])
            noise = rng.standard_normal((k, dim)) / np.sqrt(max(dim, 1))
            out_feat.append(latent_app[a_idx[split]] + (sig_f[split] + 0.4)[:, None] * noise)
            out_ids.append(grid.object_ids[a_idx[split]])
            out_src.append(np.full(k, SOURCE_SPLIT, np.int8))

    _false_positives(rng, p, frames, world_from_vehicle, range_m, proto, out_boxes, out_frame,
                     out_cls, out_logit, out_speed, out_accel, out_feat, out_ids, out_src)

    frame = np.concatenate(out_frame).astype(np.int64)
    all_boxes = np.concatenate(out_boxes)
    all_boxes[:, 6] = wrap_angle(all_boxes[:, 6])
    scores = _sigmoid(np.concatenate(out_logit)).astype(np.float32)
    in_range = np.hypot(all_boxes[:, 0], all_boxes[:, 1]) <= range_m
    order = np.lexsort((-scores, frame))
    order = order[in_range[order]]
    feats = _unit(np.concatenate(out_feat)).astype(np.float32) if dim else np.zeros(
        (len(frame), 0), np.float32)
    types = np.asarray([t.value for t in CLASS_TYPES], np.int8)[np.concatenate(out_cls)]
    return Detections(
        frame=frame[order],
        boxes=all_boxes[order],
        types=types[order],
        scores=scores[order],
        speed=np.concatenate(out_speed)[order],
        accel=np.concatenate(out_accel)[order],
        features=feats[order],
        object_ids=np.concatenate(out_ids).astype(object)[order],
        source=np.concatenate(out_src)[order],
    )


def _partial_and_gait(rng: np.random.Generator, grid: ObjectGrid, p: DetectorProfile,
                      dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dense (T, A) partial-view episodes, their signed length fractions, gait amplitude and phase.

    The gait offsets ``amp sin(phase)`` along and ``amp / 2 sin(phase / 2)`` across the heading
    are taken at the detected rows only.

    Episodes start with ``partial_start_prob * (1 + partial_points_ref / (n + 1) + 3 occlusion)``
    per frame; the signed fraction of the length cut away is ``partial_frac_sigma`` times a slowly
    varying unit AR(1) (tau = 30 frames: the centre jumps when an episode starts, then drifts),
    clipped to +-0.6. Gait: a walking pedestrian's centre moves by ``A sin(phase)`` along its
    heading and ``A/2 sin(phase/2)`` across it, the phase advancing at ``gait_hz_per_mps * speed``
    Hz (capped at 2.2 Hz) from a random start.
    """
    frames, n_obj = grid.labelled.shape
    cls_obj = grid.cls
    n_dense = grid.points.astype(np.float64)
    start = np.asarray(p.partial_start_prob)[cls_obj][None, :] * (
        1.0 + p.partial_points_ref / (n_dense + 1.0) + 3.0 * (1.0 - grid.visibility))
    partial = episodes(rng, np.clip(start, 0.0, 0.5), p.partial_mean_frames)
    frac = np.clip(np.asarray(p.partial_frac_sigma)[cls_obj][None, :]
                   * ar1(rng, (frames, n_obj), 30.0), -0.6, 0.6)
    speed = np.linalg.norm(grid.speed, axis=2)
    hz = np.minimum(p.gait_hz_per_mps * speed, 2.2)
    phase0 = np.asarray(rng.uniform(0.0, 4.0 * np.pi, n_obj))
    phase = phase0[None, :] + np.cumsum(2.0 * np.pi * hz * dt_s, axis=0)
    amp = np.where(cls_obj == 1, p.gait_amplitude_m, 0.0)[None, :] * np.clip(speed / 0.5, 0.0, 1.0)
    return partial, frac, amp, phase


def _false_positives(rng: np.random.Generator, p: DetectorProfile, frames: int,
                     world_from_vehicle: np.ndarray, range_m: float, proto: np.ndarray,
                     out_boxes: list, out_frame: list, out_cls: list, out_logit: list,
                     out_speed: list, out_accel: list, out_feat: list, out_ids: list,
                     out_src: list) -> None:
    """Appends clutter and ghost false positives to the output lists."""
    dim = p.feature_dim
    # clutter: independent every frame
    counts = rng.poisson(p.clutter_per_frame, frames)
    k = int(counts.sum())
    if k:
        frame = np.repeat(np.arange(frames), counts)
        rr = np.sqrt(rng.uniform(5.0**2, range_m**2, k))
        th = rng.uniform(-np.pi, np.pi, k)
        cls = rng.choice(3, size=k, p=np.asarray(p.clutter_type_probs) / sum(p.clutter_type_probs))
        size = _class_sizes(rng, cls)
        boxes = np.column_stack([rr * np.cos(th), rr * np.sin(th), 0.5 * size[:, 2], size,
                                 rng.uniform(-np.pi, np.pi, k)])
        score = rng.beta(*p.clutter_score_beta, size=k)
        out_boxes.append(boxes)
        out_frame.append(frame)
        out_cls.append(cls)
        out_logit.append(_logit(score))
        out_speed.append(rng.normal(0.0, 0.15, (k, 2)))
        out_accel.append(rng.normal(0.0, 0.2, (k, 2)))
        out_feat.append(rng.standard_normal((k, dim)))
        out_ids.append(np.full(k, "", dtype=object))
        out_src.append(np.full(k, SOURCE_CLUTTER, np.int8))
    # ghosts: fixed in the world for a while, with a consistent appearance
    life_lo, life_hi = p.ghost_life_frames
    n_ghost = int(rng.poisson(p.ghost_births_per_frame * (frames + life_hi)))
    if n_ghost == 0:
        return
    birth = rng.integers(-life_hi, frames, n_ghost)
    life = rng.integers(life_lo, life_hi + 1, n_ghost)
    anchor = np.clip(birth, 0, frames - 1)
    rr = np.sqrt(rng.uniform(5.0**2, (0.95 * range_m) ** 2, n_ghost))
    th = rng.uniform(-np.pi, np.pi, n_ghost)
    cls = rng.choice(3, size=n_ghost, p=np.asarray(p.ghost_type_probs) / sum(p.ghost_type_probs))
    size = _class_sizes(rng, cls)
    pose = world_from_vehicle[anchor]
    local = np.stack([rr * np.cos(th), rr * np.sin(th)], axis=1)
    world_xy = np.einsum("nij,nj->ni", pose[:, :2, :2], local) + pose[:, :2, 3]
    world_h = rng.uniform(-np.pi, np.pi, n_ghost)
    base_logit = _logit(rng.uniform(*p.ghost_score_range, n_ghost))
    latent = _unit(0.45 * proto[cls] + 0.89 * _unit(rng.standard_normal((n_ghost, dim))))
    g_idx = np.repeat(np.arange(n_ghost), life)
    g_frame = birth[g_idx] + (np.arange(len(g_idx)) - np.repeat(np.cumsum(life) - life, life))
    ok = (g_frame >= 0) & (g_frame < frames) & (rng.uniform(size=len(g_idx)) < p.ghost_detect_prob)
    g_idx, g_frame = g_idx[ok], g_frame[ok]
    m = len(g_idx)
    if m == 0:
        return
    vehicle_from_world = inverse_pose(world_from_vehicle)[g_frame]
    xy = (np.einsum("nij,nj->ni", vehicle_from_world[:, :2, :2], world_xy[g_idx])
          + vehicle_from_world[:, :2, 3])
    yaw = np.arctan2(vehicle_from_world[:, 1, 0], vehicle_from_world[:, 0, 0])
    xy += rng.normal(0.0, 0.08, (m, 2))
    sz = size[g_idx] * (1.0 + rng.normal(0.0, 0.03, (m, 3)))
    boxes = np.column_stack([xy, 0.5 * sz[:, 2], sz, world_h[g_idx] + yaw + rng.normal(0, 0.05, m)])
    out_boxes.append(boxes)
    out_frame.append(g_frame)
    out_cls.append(cls[g_idx])
    out_logit.append(base_logit[g_idx] + rng.normal(0.0, 0.3, m))
    out_speed.append(rng.normal(0.0, 0.05, (m, 2)))
    out_accel.append(rng.normal(0.0, 0.1, (m, 2)))
    out_feat.append(latent[g_idx] + 0.4 * rng.standard_normal((m, dim)) / np.sqrt(max(dim, 1)))
    out_ids.append(np.full(m, "", dtype=object))
    out_src.append(np.full(m, SOURCE_GHOST, np.int8))
