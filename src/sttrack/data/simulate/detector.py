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
import math
from typing import Any

import numba
import numpy as np

from sttrack.data.simulate.config import CLASS_TYPES, DetectorProfile
from sttrack.data.simulate.world import vehicle_sizes
from sttrack.geometry.transforms import inverse_pose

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
    flip_start, partial_start = _start_probs(
        np.ascontiguousarray(grid.points), np.ascontiguousarray(grid.visibility, np.float64),
        np.ascontiguousarray(cls_obj, np.int64), np.asarray(p.flip_start_prob, np.float64),
        float(p.flip_points_ref), np.asarray(p.partial_start_prob, np.float64),
        float(p.partial_points_ref))
    flipped_dense = episodes(rng, flip_start, p.flip_mean_frames)
    size_bias = rng.standard_normal((n_obj, 3)) * np.asarray(p.size_bias_sigma_frac)[cls_obj][:, None]
    latent_app = _unit(0.45 * proto[cls_obj] + 0.89 * _unit(rng.standard_normal((n_obj, dim))))
    split_ok_obj = (cls_obj == 0) & (grid.boxes[0, :, 3] > p.split_min_length_m)
    split_dense = episodes(rng, np.broadcast_to(np.where(split_ok_obj, p.split_start_prob, 0.0),
                                                shape), p.split_mean_frames)
    partial_dense, frac_latent, gait_phase = _partial_and_gait(rng, grid, p, dt_s, partial_start)

    t_idx, a_idx, cls, n = t_idx[hit], a_idx[hit], cls[hit], n[hit]
    flat = t_idx * n_obj + a_idx  # rows of the dense grid, gathered flat (the same values)

    def at(dense: np.ndarray) -> np.ndarray:
        return dense.reshape(frames * n_obj, *dense.shape[2:])[flat]

    m = len(t_idx)
    white = rng.standard_normal((m, 8))
    dense = {"visibility": grid.visibility, "dtheta": grid.dtheta, "partial": partial_dense,
             "frac_latent": frac_latent, "phase": gait_phase, "speed": grid.speed,
             "accel": grid.accel, "bias_lon": bias_lon, "bias_lat": bias_lat,
             "bias_head": bias_head, "flipped": flipped_dense, "score_latent": score_latent,
             "motion": motion}
    boxes, score_logit, det_speed, det_accel, sig_f = _detected_rows(
        p, flat, a_idx, cls, n, at(grid.boxes), dense, size_bias, white)

    # --- types (cyclists confused with pedestrians)
    det_cls = cls.copy()
    det_cls[(cls == 2) & (rng.uniform(size=m) < p.cyclist_as_pedestrian_prob)] = 1

    # --- appearance
    feats = _observe(latent_app, a_idx, sig_f, rng.standard_normal((m, dim)),
                     float(np.sqrt(max(dim, 1))))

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
    _wrap_column(all_boxes, 6)
    scores = _sigmoid(np.concatenate(out_logit)).astype(np.float32)
    in_range = np.hypot(all_boxes[:, 0], all_boxes[:, 1]) <= range_m
    order = _frame_score_order(frame, scores)
    order = order[in_range[order]]
    feats = _unit32(np.concatenate(out_feat), order) if dim else np.zeros((len(order), 0),
                                                                          np.float32)
    types = np.asarray([t.value for t in CLASS_TYPES], np.int8)[np.concatenate(out_cls)]
    return Detections(
        frame=frame[order],
        boxes=all_boxes[order],
        types=types[order],
        scores=scores[order],
        speed=np.concatenate(out_speed)[order],
        accel=np.concatenate(out_accel)[order],
        features=feats,
        object_ids=np.concatenate(out_ids).astype(object)[order],
        source=np.concatenate(out_src)[order],
    )


def _frame_score_order(frame: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """``np.lexsort((-scores, frame))``: by frame, then by descending score, ties in row order.

    One stable sort of a packed key (the frame in the high 32 bits, the complement of the score's
    bits in the low ones: non-negative float32 scores order as their bit patterns); the lexsort
    itself where a score is NaN or negative, or a frame outside [0, 2^32).
    """
    if (len(frame) == 0 or not (scores >= 0.0).all() or frame.min() < 0
            or frame.max() >= 2**32):
        return np.lexsort((-scores, frame))
    bits = np.ascontiguousarray(scores, np.float32).view(np.uint32).astype(np.uint64)
    key = (frame.astype(np.uint64) << np.uint64(32)) | (np.uint64(0xFFFFFFFF) - bits)
    return np.argsort(key, kind="stable")


@numba.njit(cache=True, inline="always")
def _pairwise_sum(a: np.ndarray, n: int) -> float:
    """The pairwise summation of numpy for ``a[:n]``, n <= 128 (eight accumulators, then the rest)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
    r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
    i = 8
    while i < n - (n % 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@numba.njit(cache=True)
def _unit32_kernel(v: np.ndarray, rows: np.ndarray) -> np.ndarray:
    dim = v.shape[1]
    out = np.empty((len(rows), dim), np.float32)
    sq = np.empty(dim)
    for q in range(len(rows)):
        r = rows[q]
        for d in range(dim):
            sq[d] = v[r, d] * v[r, d]
        norm = math.sqrt(_pairwise_sum(sq, dim))
        norm = norm if (norm >= 1e-9 or norm != norm) else 1e-9  # np.maximum
        for d in range(dim):
            out[q, d] = np.float32(v[r, d] / norm)
    return out


def _unit32(v: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``_unit(v).astype(np.float32)[rows]`` in one pass (numpy's norm: its pairwise sum).

    For at most 128 columns (numpy sums longer rows in blocks); wider ``v`` take the numpy path.
    """
    if v.shape[1] > 128:
        return _unit(v).astype(np.float32)[rows]
    return _unit32_kernel(np.ascontiguousarray(v, np.float64), np.ascontiguousarray(rows, np.int64))


def _detected_rows(p: DetectorProfile, flat: np.ndarray, a_idx: np.ndarray, cls: np.ndarray,
                   n: np.ndarray, box: np.ndarray, dense: dict[str, Any], size_bias: np.ndarray,
                   white: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Box, score and motion of the detected rows: box errors, IoU score, motion errors.

    The transcendental functions run in numpy (their bits are numpy's), the arithmetic around
    them in two numba passes that read the dense grids at the rows themselves and apply numpy's
    operations in numpy's order (pinned to the numpy expressions by
    ``tests/data/simulate/test_detector_rows.py``).

    Args:
        p: noise levels.
        flat: (R,) rows' flat indices into the (T, A) grid.
        a_idx: (R,) object index of each row.
        cls: (R,) class index.
        n: (R,) lidar points (float).
        box: (R, 7) true boxes.
        dense: the (T, A) grids: ``visibility``, ``dtheta`` (azimuth offset of the visible part),
            ``partial`` (bool episodes), ``frac_latent`` (unit AR(1) of the cut fraction),
            ``phase`` (gait phase), ``bias_lon``, ``bias_lat``, ``bias_head`` (AR(1) biases),
            ``flipped`` (bool episodes), ``score_latent``, ``motion`` (four AR(1) latents), and
            the (T, A, 2) ``speed`` and ``accel`` of the truth.
        size_bias: (A, 3) per-object size bias.
        white: (R, 8) white normals.

    Returns:
        (R, 7) detected boxes, (R,) score logits, (R, 2) speed and acceleration estimates and
        (R,) appearance noise levels.
    """
    def flat_of(name: str, dtype: type = np.float64) -> np.ndarray:
        a = dense[name]
        return np.ascontiguousarray(a, dtype).reshape(a.shape[0] * a.shape[1], *a.shape[2:])

    flat = np.ascontiguousarray(flat, np.int64)
    x, y, heading = box[:, 0], box[:, 1], box[:, 6]
    r = np.hypot(x, y)
    theta = np.arctan2(y, x)
    ch, sh = np.cos(heading), np.sin(heading)
    rel = heading - theta
    phase = flat_of("phase")[flat]
    trig = np.stack([ch, sh, np.cos(theta), np.sin(theta), np.cos(rel), np.sin(rel),
                     np.sin(phase), np.sin(0.5 * phase)])
    tables = np.stack([np.asarray(v, np.float64) for v in (
        p.longitudinal_factor, p.center_bias_sigma_m, p.center_white_sigma_m,
        p.size_white_sigma_frac, p.heading_bias_sigma_rad, p.heading_white_sigma_rad,
        p.score_bias, p.partial_frac_sigma)])
    cls = np.ascontiguousarray(cls, np.int64)
    box = np.ascontiguousarray(box)
    speed, vis = flat_of("speed"), flat_of("visibility")
    out, g, h_wrap = _box_errors(
        flat, np.ascontiguousarray(a_idx, np.int64), cls, n, box, r, trig, vis, flat_of("dtheta"),
        flat_of("partial", np.bool_), flat_of("frac_latent"), speed, flat_of("bias_lon"),
        flat_of("bias_lat"), flat_of("bias_head"), flat_of("flipped", np.bool_),
        np.ascontiguousarray(size_bias, np.float64), white, tables, p.error_range_scale_m,
        p.error_points_ref, p.occlusion_bias_frac, p.occlusion_lateral_gain,
        p.occlusion_shrink_frac, p.gait_amplitude_m)
    log_n = np.log1p(n)
    consts = np.array([p.score_iou_gain, p.score_points_gain, float(np.log(1000.0)),
                       p.score_sigma, p.static_speed_mps, p.velocity_sigma_static_mps,
                       p.velocity_sigma_moving_mps, p.velocity_sigma_per_speed,
                       p.accel_sigma_static_mps2, p.accel_sigma_moving_mps2, p.accel_gain,
                       p.feature_sigma, p.feature_occlusion_sigma, p.feature_range_sigma])
    mo = [np.ascontiguousarray(mm, np.float64).reshape(-1) for mm in dense["motion"]]
    score_logit, det_speed, det_accel, sig_f = _score_and_motion(
        flat, cls, box, out, g, h_wrap, log_n, r, trig, vis, flat_of("score_latent"), white,
        speed, flat_of("accel"), mo[0], mo[1], mo[2], mo[3], tables, consts)
    return out, score_logit, det_speed, det_accel, sig_f


@numba.njit(cache=True)
def _start_probs(points: np.ndarray, vis: np.ndarray, cls: np.ndarray, flip_prob: np.ndarray,
                 flip_ref: float, partial_prob: np.ndarray, partial_ref: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(T, A) start probabilities of flip and partial-view episodes, clipped to [0, 0.5]."""
    frames, n_obj = points.shape
    flip = np.empty((frames, n_obj))
    partial = np.empty((frames, n_obj))
    for t in range(frames):
        for a in range(n_obj):
            c = cls[a]
            nd = float(points[t, a])
            flip[t, a] = _np_clip(flip_prob[c] * (1.0 + flip_ref / (nd + 1.0)), 0.0, 0.5)
            partial[t, a] = _np_clip(
                partial_prob[c] * (1.0 + partial_ref / (nd + 1.0) + 3.0 * (1.0 - vis[t, a])),
                0.0, 0.5)
    return flip, partial


@numba.njit(cache=True)
def _gait_phase(speed: np.ndarray, phase0: np.ndarray, hz_per_mps: float, dt: float
                ) -> np.ndarray:
    """(T, A) gait phase: ``phase0`` plus the running sum of ``2 pi min(k |v|, 2.2) dt``."""
    frames, n_obj = speed.shape[0], speed.shape[1]
    out = np.empty((frames, n_obj))
    for a in range(n_obj):
        acc = 0.0
        for t in range(frames):
            vx, vy = speed[t, a, 0], speed[t, a, 1]
            hz = _np_min(hz_per_mps * math.sqrt(vx * vx + vy * vy), 2.2)
            inc = 2.0 * math.pi * hz * dt
            acc = inc if t == 0 else acc + inc
            out[t, a] = phase0[a] + acc
    return out


@numba.njit(cache=True, inline="always")
def _wrap_angle(a: float) -> float:
    """:func:`~sttrack.geometry.transforms.wrap_angle` of a float, bit for bit.

    numba's float ``%`` is Python's (and ``np.mod``'s) remainder: fmod, then the divisor's sign.
    """
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return w - 2.0 * math.pi if w >= math.pi else w


@numba.njit(cache=True)
def _wrap_column(a: np.ndarray, col: int) -> None:
    """``a[:, col] = wrap_angle(a[:, col])`` in place."""
    for r in range(a.shape[0]):
        a[r, col] = _wrap_angle(a[r, col])


@numba.njit(cache=True, inline="always")
def _np_max(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN-propagating; of equals, e.g. 0 and -0, the second)."""
    return a if (a > b or a != a) else b


@numba.njit(cache=True, inline="always")
def _np_min(a: float, b: float) -> float:
    """``np.minimum`` of two floats (NaN-propagating; of equals, e.g. 0 and -0, the second)."""
    return a if (a < b or a != a) else b


@numba.njit(cache=True, inline="always")
def _np_clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of a float: a bound only where ``x`` is beyond it (``x`` itself at equality)."""
    y = lo if x < lo else x
    return hi if y > hi else y


@numba.njit(cache=True)
def _box_errors(flat: np.ndarray, a_idx: np.ndarray, cls: np.ndarray, n: np.ndarray,
                box: np.ndarray, r: np.ndarray, trig: np.ndarray, vis: np.ndarray,
                dtheta: np.ndarray, partial: np.ndarray, frac_latent: np.ndarray,
                speed: np.ndarray, bias_lon: np.ndarray, bias_lat: np.ndarray,
                bias_head: np.ndarray, flipped: np.ndarray, size_bias: np.ndarray,
                white: np.ndarray, tables: np.ndarray, range_scale: float, points_ref: float,
                bias_frac: float, lateral_gain: float, shrink_frac: float, gait_amp: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The detected boxes, the error scale ``g`` and the wrapped double heading error.

    The dense inputs are flat (T * A) grids read at ``flat``.
    """
    rows = len(n)
    out = np.empty((rows, 7))
    g_out = np.empty(rows)
    h_out = np.empty(rows)
    for q in range(rows):
        c = cls[q]
        fq = flat[q]
        aq = a_idx[q]
        x, y = box[q, 0], box[q, 1]
        length, width, height, heading = box[q, 3], box[q, 4], box[q, 5], box[q, 6]
        ch, sh, ct, st = trig[0, q], trig[1, q], trig[2, q], trig[3, q]
        occ = 1.0 - vis[fq]
        g = (1.0 + r[q] / range_scale) * (1.0 + math.sqrt(points_ref / (n[q] + 1.0)))
        sb, sw = tables[1, c], tables[2, c]
        e_lon = g * tables[0, c] * (sb * bias_lon[fq] + sw * white[q, 0])
        e_lat = g * (sb * bias_lat[fq] + sw * white[q, 1])
        ex = e_lon * ch - e_lat * sh
        ey = e_lon * sh + e_lat * ch
        extent = 0.5 * (abs(length * trig[4, q]) + abs(width * trig[5, q]))
        toward = bias_frac * occ * extent
        side = lateral_gain * r[q] * dtheta[fq]
        # partial view: the box covers the seen part (length shrunk by |f|), centred toward its
        # end; gait: a walking pedestrian's centre oscillates (amplitude grows to 0.5 m/s)
        cut_q = _np_clip(tables[7, c] * frac_latent[fq], -0.6, 0.6) if partial[fq] else 0.0
        vx, vy = speed[fq, 0], speed[fq, 1]
        amp = (gait_amp if c == 1 else 0.0) * _np_clip(math.sqrt(vx * vx + vy * vy) / 0.5, 0.0,
                                                       1.0)
        shift = 0.5 * cut_q * length + amp * trig[6, q]
        lat = 0.5 * amp * trig[7, q]
        gx = shift * ch - lat * sh
        gy = shift * sh + lat * ch
        out[q, 0] = x + ex + gx - toward * ct - side * st
        out[q, 1] = y + ey + gy - toward * st + side * ct
        swf = tables[3, c]
        f0 = 1.0 + size_bias[aq, 0] + white[q, 2] * swf
        f1 = 1.0 + size_bias[aq, 1] + white[q, 3] * swf
        f2 = 1.0 + size_bias[aq, 2] + white[q, 4] * swf
        shrink = shrink_frac * occ
        det_h = _np_max(height * f2 * (1.0 - 0.3 * shrink), 0.1 * height)
        out[q, 2] = 0.5 * det_h + 0.03 * g * white[q, 5]
        out[q, 3] = _np_max(length * f0 * (1.0 - shrink) * (1.0 - abs(cut_q)), 0.1 * length)
        out[q, 4] = _np_max(width * f1 * (1.0 - shrink), 0.1 * width)
        out[q, 5] = det_h
        h_err = g * (tables[4, c] * bias_head[fq] + tables[5, c] * white[q, 6])
        out[q, 6] = _wrap_angle(heading + h_err + math.pi * (1.0 if flipped[fq] else 0.0))
        g_out[q] = g
        h_out[q] = _wrap_angle(2.0 * h_err)
    return out, g_out, h_out


@numba.njit(cache=True)
def _score_and_motion(flat: np.ndarray, cls: np.ndarray, box: np.ndarray, det: np.ndarray,
                      g: np.ndarray, h_wrap: np.ndarray, log_n: np.ndarray, r: np.ndarray,
                      trig: np.ndarray, vis: np.ndarray, score_latent: np.ndarray,
                      white: np.ndarray, gt_speed: np.ndarray, gt_accel: np.ndarray,
                      mo0: np.ndarray, mo1: np.ndarray, mo2: np.ndarray, mo3: np.ndarray,
                      tables: np.ndarray, consts: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Score logits (IoU against the true box), motion estimates and appearance noise levels.

    The dense inputs are flat (T * A) grids read at ``flat``.
    """
    rows = len(g)
    logit = np.empty(rows)
    speed_out = np.empty((rows, 2))
    accel_out = np.empty((rows, 2))
    sig_f = np.empty(rows)
    iou_gain, points_gain, log_1000, score_sigma = consts[0], consts[1], consts[2], consts[3]
    for q in range(rows):
        fq = flat[q]
        x, y = box[q, 0], box[q, 1]
        length, width, height = box[q, 3], box[q, 4], box[q, 5]
        det_z, det_l, det_w, det_h = det[q, 2], det[q, 3], det[q, 4], det[q, 5]
        ch, sh = trig[0, q], trig[1, q]
        dx, dy = det[q, 0] - x, det[q, 1] - y
        d_lon = dx * ch + dy * sh
        d_lat = -dx * sh + dy * ch
        o_l = _np_max(_np_min(0.5 * length, d_lon + 0.5 * det_l)
                      - _np_max(-0.5 * length, d_lon - 0.5 * det_l), 0.0)
        o_w = _np_max(_np_min(0.5 * width, d_lat + 0.5 * det_w)
                      - _np_max(-0.5 * width, d_lat - 0.5 * det_w), 0.0)
        o_h = _np_max(_np_min(height, det_z + 0.5 * det_h) - _np_max(0.0, det_z - 0.5 * det_h),
                      0.0)
        h_mod = abs(h_wrap[q] / 2.0)
        inter = o_l * o_w * o_h * _np_min(_np_max(1.0 - 1.2 * h_mod, 0.0), 1.0)
        iou = inter / _np_max(length * width * height + det_l * det_w * det_h - inter, 1e-9)
        logit[q] = (tables[6, cls[q]] + iou_gain * (iou - 0.7) + points_gain * log_n[q] / log_1000
                    + score_sigma * (0.6 * score_latent[fq] + 0.8 * white[q, 7]))
        vx, vy = gt_speed[fq, 0], gt_speed[fq, 1]
        speed = math.sqrt(vx * vx + vy * vy)
        range_factor = 1.0 + r[q] / 100.0
        if speed < consts[4]:
            sig_v = consts[5] * range_factor
            sig_a = consts[8] * range_factor
        else:
            sig_v = (consts[6] + consts[7] * speed) * range_factor
            sig_a = (consts[9] * (1.0 + 0.03 * speed)) * range_factor
        lon, lat = sig_v * mo0[fq], 0.7 * sig_v * mo1[fq]
        speed_out[q, 0] = vx + (lon * ch - lat * sh)
        speed_out[q, 1] = vy + (lon * sh + lat * ch)
        lon, lat = sig_a * mo2[fq], 0.7 * sig_a * mo3[fq]
        accel_out[q, 0] = consts[10] * gt_accel[fq, 0] + (lon * ch - lat * sh)
        accel_out[q, 1] = consts[10] * gt_accel[fq, 1] + (lon * sh + lat * ch)
        sig_f[q] = consts[11] + consts[12] * (1.0 - vis[fq]) + consts[13] * r[q] / 75.0
    return logit, speed_out, accel_out, sig_f


def _partial_and_gait(rng: np.random.Generator, grid: ObjectGrid, p: DetectorProfile,
                      dt_s: float, start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense (T, A) partial-view episodes, the unit AR(1) of their length fractions, gait phase.

    The fraction and the gait amplitude are taken at the detected rows only
    (:func:`_detected_rows`).

    Episodes start with ``start`` = ``partial_start_prob * (1 + partial_points_ref / (n + 1) + 3
    occlusion)`` per frame (:func:`_start_probs`); the signed fraction of the length cut away is
    ``partial_frac_sigma`` times a slowly varying unit AR(1) (tau = 30 frames: the centre jumps
    when an episode starts, then drifts), clipped to +-0.6. Gait: a walking pedestrian's centre
    moves by ``A sin(phase)`` along its heading and ``A/2 sin(phase/2)`` across it, the phase
    advancing at ``gait_hz_per_mps * speed`` Hz (capped at 2.2 Hz) from a random start, ``A`` the
    gait amplitude times ``min(speed / 0.5, 1)``.
    """
    frames, n_obj = grid.labelled.shape
    partial = episodes(rng, start, p.partial_mean_frames)
    frac_latent = ar1(rng, (frames, n_obj), 30.0)
    phase0 = np.asarray(rng.uniform(0.0, 4.0 * np.pi, n_obj))
    phase = _gait_phase(np.ascontiguousarray(grid.speed, np.float64), phase0,
                        float(p.gait_hz_per_mps), float(dt_s))
    return partial, frac_latent, phase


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
