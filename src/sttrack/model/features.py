"""The one detection-feature function of STT, shared by training and inference (paper §III-B).

Every detection a track sees — its history and its context detections at t — is described in the
track's **reference frame** (convention :data:`FRAME_CONVENTION`): the origin is the world position
of the track's most recent associated detection, and the x axis is that detection's heading, turned
by 180 degrees where it points against the track's course (:func:`reference_yaw`). With detections
given in the world frame (through the poses), one track's whole history lives in one consistent
frame, and the frame is a function of the track's own detections only: subtracting the origin makes
the features invariant to translation, and taking the axes from the object makes them invariant
to rotation — of the ego (its yaw never enters) and of the world (no map direction is special).
The model never sees where in the world, where around the ego, or which way relative to the ego or
the map a track is.

For a detection the feature vector (``C = BASE_DIM + F`` columns, float32) holds:

====== =====================================================================
column content
====== =====================================================================
0-2    position relative to the origin, rotated into the frame, / ``POS_SCALE_M``
3-5    log length, width, height
6-7    sin, cos of the heading in the frame
8-9    detector velocity in the frame / ``VEL_SCALE_MPS`` (0 where absent)
10-11  detector acceleration in the frame / ``ACC_SCALE_MPS2`` (0 where absent)
12     motion present flag (1 where the detector gave velocity)
13     time offset ``t_det - tau`` in seconds (<= 0 for history, > 0 for context)
14     detector score
15-19  one-hot object type (Waymo enum 0..4)
20     appearance present flag
21..   appearance embedding (0 where absent)
====== =====================================================================

Detections without appearance embeddings (Waymo prediction files carry none) or without detector
motion get zeros and a 0 flag; training drops both at random (:func:`drop_optional`) so one model
serves data with and without them.

States ``[x, y, vx, vy, ax, ay]`` are expressed in the same reference frame (position relative to
the origin); :func:`states_to_reference` and :func:`states_to_world` convert them.

This module is numpy (and numba, for the online tracker's compiled versions at the end) only; torch
conversions live in :mod:`sttrack.model.modules`.
"""

from __future__ import annotations

import numba
import numpy as np

from sttrack.types import Float32Array, FloatArray

FRAME_CONVENTION = "track-heading-v1"
"""Name of the reference-frame convention; saved in checkpoints, which are refused if it differs.

The former convention, ``"ego-axes"`` (axes of the ego frame at the query time), is what
checkpoints without the field were trained with."""

COURSE_MIN_SPEED_MPS = 0.5
"""The detector's velocity gives the course (the frame's sign) at or above this speed."""
COURSE_MIN_DISPLACEMENT_M = 1.0
"""Without detector velocity, the history's displacement gives the course at or above this."""

POS_SCALE_M = 10.0
VEL_SCALE_MPS = 10.0
ACC_SCALE_MPS2 = 5.0
NUM_TYPES = 5

COL_MOTION = slice(8, 12)
COL_MOTION_FLAG = 12
COL_DT = 13
COL_APPEARANCE_FLAG = 20
BASE_DIM = 21
"""Number of feature columns before the appearance embedding."""

WORLD_DIM = 13
"""Columns of a world-frame detection record (see :func:`world_records`)."""


def feature_dim(appearance_dim: int) -> int:
    """Number of feature columns for embeddings of size ``appearance_dim``."""
    return BASE_DIM + int(appearance_dim)


def world_records(
    boxes_world: FloatArray,
    speed_world: FloatArray,
    accel_world: FloatArray,
    types: np.ndarray,
    scores: np.ndarray,
) -> FloatArray:
    """Packs world-frame detections into the (N, 13) record the feature function reads.

    Args:
        boxes_world: (N, 7) boxes in the world frame (heading = world yaw).
        speed_world: (N, 2) detector velocity along world axes; NaN where null.
        accel_world: (N, 2) detector acceleration along world axes; NaN where null.
        types: (N,) object types.
        scores: (N,) detector scores.

    Returns:
        (N, 13) float64: 7 box columns, speed (2), accel (2), type, score.
    """
    n = len(boxes_world)
    return np.concatenate(
        [
            np.asarray(boxes_world, np.float64).reshape(n, 7),
            np.asarray(speed_world, np.float64).reshape(n, 2),
            np.asarray(accel_world, np.float64).reshape(n, 2),
            np.asarray(types, np.float64).reshape(n, 1),
            np.asarray(scores, np.float64).reshape(n, 1),
        ],
        axis=1,
    )


def detection_features(
    records: FloatArray,
    appearance: np.ndarray,
    dt_s: FloatArray,
    origin_world: FloatArray,
    yaw_ref_rad: FloatArray,
) -> Float32Array:
    """Features of detections in their tracks' reference frames (the module docstring's table).

    All leading dimensions ``...`` broadcast: e.g. records (B, T, 13) with origins (B, 1, 3).

    Args:
        records: (..., 13) world-frame detection records from :func:`world_records`.
        appearance: (..., F) embeddings, NaN rows where absent (F may be 0).
        dt_s: (...) detection time minus the query time, seconds.
        origin_world: (..., 3) world position of each track's reference point.
        yaw_ref_rad: (...) world yaw of the reference frame's x axis.

    Returns:
        (..., BASE_DIM + F) float32 features.
    """
    out = frame_free_features(records, appearance)
    write_frame_features(out, records, dt_s, origin_world, yaw_ref_rad)
    return out


def frame_free_features(records: FloatArray, appearance: np.ndarray) -> Float32Array:
    """The columns of :func:`detection_features` that depend on the detection alone.

    Log size, score, type, appearance and its flag; the other columns are 0. They are the same in
    every frame, so the online tracker computes them once per detection and completes them each
    frame with :func:`write_frame_features`.

    Args:
        records: (..., 13) world-frame detection records from :func:`world_records`.
        appearance: (..., F) embeddings, NaN rows where absent (F may be 0).

    Returns:
        (..., BASE_DIM + F) float32 features.
    """
    records = np.asarray(records, np.float64)
    shape = records.shape[:-1]
    appearance = np.asarray(appearance, np.float32)
    f = appearance.shape[-1]
    out = np.zeros((*shape, BASE_DIM + f), np.float32)
    out[..., 3:6] = np.log(np.maximum(records[..., 3:6], 1e-3))
    out[..., 14] = records[..., 12]
    types = np.clip(records[..., 11].astype(np.int64), 0, NUM_TYPES - 1)
    out[..., 15:20] = np.arange(NUM_TYPES) == types[..., None]
    if f:
        present = np.isfinite(appearance).all(axis=-1)
        out[..., COL_APPEARANCE_FLAG] = present
        out[..., BASE_DIM:] = np.where(present[..., None], appearance, 0.0)
    return out


def write_frame_features(out: Float32Array, records: FloatArray, dt_s: FloatArray,
                         origin_world: FloatArray, yaw_ref_rad: FloatArray) -> None:
    """Writes the reference-frame and time columns of :func:`detection_features` into ``out``.

    Position, heading, detector motion and its flag, time offset; the other columns are left.

    Args:
        out: (..., BASE_DIM + F) features to complete, e.g. from :func:`frame_free_features`.
        records: (..., 13) world-frame detection records.
        dt_s: (...) detection time minus the query time, seconds.
        origin_world: (..., 3) world position of each track's reference point.
        yaw_ref_rad: (...) world yaw of the reference frame's x axis.
    """
    records = np.asarray(records, np.float64)
    # World -> reference frame: rotate by -yaw_ref, (x, y) -> (c x + s y, c y - s x).
    c, s = np.cos(yaw_ref_rad), np.sin(yaw_ref_rad)
    rel = records[..., 0:3] - origin_world
    out[..., 0] = (c * rel[..., 0] + s * rel[..., 1]) / POS_SCALE_M
    out[..., 1] = (c * rel[..., 1] - s * rel[..., 0]) / POS_SCALE_M
    out[..., 2] = rel[..., 2] / POS_SCALE_M
    heading = records[..., 6] - yaw_ref_rad
    out[..., 6] = np.sin(heading)
    out[..., 7] = np.cos(heading)
    motion = np.empty((*out.shape[:-1], 4))  # speed, accel in the frame; NaN where absent
    motion[..., 0] = c * records[..., 7] + s * records[..., 8]
    motion[..., 1] = c * records[..., 8] - s * records[..., 7]
    motion[..., 2] = c * records[..., 9] + s * records[..., 10]
    motion[..., 3] = c * records[..., 10] - s * records[..., 9]
    finite = np.isfinite(motion)
    out[..., COL_MOTION_FLAG] = finite[..., 0] & finite[..., 1]
    motion[~finite] = 0.0
    out[..., 8:10] = motion[..., 0:2] / VEL_SCALE_MPS
    out[..., 10:12] = motion[..., 2:4] / ACC_SCALE_MPS2
    out[..., COL_DT] = dt_s


def reference_yaw(hist_records: FloatArray, hist_valid: np.ndarray) -> FloatArray:
    """World yaw of each track's reference frame x axis, from the track's own detections.

    The axis is the heading of the most recent detection (slot 0), which the detector measures
    for one detection already (a new track has a frame) and which is defined for a static object.
    Its sign follows the track's **course** where there is one: the axis is turned by 180 degrees
    where it points against the course (a detector's 180-degree heading flip does not flip the
    frame of a moving track). The course is the most recent detection's own velocity estimate if
    it is at least :data:`COURSE_MIN_SPEED_MPS`, else the displacement from the oldest valid
    history detection to the most recent one if it is at least :data:`COURSE_MIN_DISPLACEMENT_M`
    (detections without velocity, e.g. WOD prediction files), else there is none and the heading
    is used as measured (a static object's frame may flip with its detection; features and states
    flip with it, consistently). Everything here is built from world-frame quantities of the track,
    so rotating the world (or the ego) by phi adds phi to the result.

    Args:
        hist_records: (..., T, 13) world-frame records of the history, most recent first.
        hist_valid: (..., T) bool; slot 0 must be valid.

    Returns:
        (...) reference yaw in [-pi, pi).
    """
    rec = np.asarray(hist_records, np.float64)
    valid = np.asarray(hist_valid, bool)
    heading = rec[..., 0, 6]
    speed = rec[..., 0, 7:9]
    detector_course = np.isfinite(speed).all(axis=-1) & (
        np.hypot(speed[..., 0], speed[..., 1]) >= COURSE_MIN_SPEED_MPS)
    last = valid.shape[-1] - 1 - np.argmax(valid[..., ::-1], axis=-1)  # oldest valid slot
    oldest = np.take_along_axis(rec[..., 0:2], last[..., None, None], axis=-2)[..., 0, :]
    shift = rec[..., 0, 0:2] - oldest
    moved = np.hypot(shift[..., 0], shift[..., 1]) >= COURSE_MIN_DISPLACEMENT_M
    course = np.where(detector_course[..., None], np.nan_to_num(speed), shift)
    has_course = detector_course | moved
    along = np.cos(heading) * course[..., 0] + np.sin(heading) * course[..., 1]
    yaw = np.where(has_course & (along < 0.0), heading + np.pi, heading)
    return np.asarray(np.mod(yaw + np.pi, 2.0 * np.pi) - np.pi)


def drop_optional(features: Float32Array, drop_appearance: np.ndarray,
                  drop_motion: np.ndarray) -> Float32Array:
    """Removes appearance and/or detector motion, as if the detector had not provided them.

    Args:
        features: (B, ..., C) features from :func:`detection_features`.
        drop_appearance: (B,) bool, samples whose appearance is dropped.
        drop_motion: (B,) bool, samples whose detector motion is dropped.

    Returns:
        (B, ..., C) features (a copy where anything was dropped).
    """
    if not (np.any(drop_appearance) or np.any(drop_motion)):
        return features
    out = features.copy()
    out[drop_appearance, ..., COL_APPEARANCE_FLAG:] = 0.0
    out[drop_motion, ..., COL_MOTION] = 0.0
    out[drop_motion, ..., COL_MOTION_FLAG] = 0.0
    return out


def states_to_reference(states_world: FloatArray, origin_world: FloatArray,
                        yaw_ref_rad: FloatArray) -> FloatArray:
    """World-frame states to reference-frame states.

    Args:
        states_world: (..., 6) x, y, vx, vy, ax, ay along world axes.
        origin_world: (..., 2 or 3) reference points (only x, y are used).
        yaw_ref_rad: (...) world yaw of the reference frames.

    Returns:
        (..., 6) states relative to the origins, along the reference axes.
    """
    states = np.asarray(states_world, np.float64)
    rel = np.array(np.broadcast_to(states, np.broadcast_shapes(states.shape,
                                                               np.shape(yaw_ref_rad) + (6,))))
    rel[..., 0:2] -= origin_world[..., :2]
    return _rotate_states(rel, np.cos(yaw_ref_rad), -np.sin(yaw_ref_rad))


def states_to_world(states_ref: FloatArray, origin_world: FloatArray,
                    yaw_ref_rad: FloatArray) -> FloatArray:
    """Inverse of :func:`states_to_reference`.

    Args:
        states_ref: (..., 6) reference-frame states.
        origin_world: (..., 2 or 3) reference points.
        yaw_ref_rad: (...) world yaw of the reference frames.

    Returns:
        (..., 6) world-frame states.
    """
    out = _rotate_states(np.asarray(states_ref, np.float64), np.cos(yaw_ref_rad),
                         np.sin(yaw_ref_rad))
    out[..., 0:2] += origin_world[..., :2]
    return out


def _rotate_states(states: FloatArray, cos: FloatArray, sin: FloatArray) -> FloatArray:
    """Rotates the (x, y), (vx, vy) and (ax, ay) pairs of (..., 6) states by an angle.

    Args:
        states: (..., 6) states.
        cos: (...) cosines of the angles (broadcast with the states).
        sin: (...) sines.

    Returns:
        (..., 6) rotated states.
    """
    cos, sin = np.asarray(cos)[..., None], np.asarray(sin)[..., None]
    x, y = states[..., 0::2], states[..., 1::2]
    out = np.empty(np.broadcast_shapes(states.shape, cos.shape[:-1] + (6,)))
    out[..., 0::2] = cos * x - sin * y
    out[..., 1::2] = sin * x + cos * y
    return out


# Compiled versions of the feature functions for the online tracker (issue 14). They compute the
# same float64 operations in the same order as the numpy functions above (no fast-math, so no
# contraction into fused multiply-adds; numba's sin, cos, hypot and float modulo give the same
# bits as numpy's here), in one pass over the rows instead of ~40 numpy calls on small arrays.
# tests/model/test_features_fast.py checks them against the numpy functions.


@numba.njit(cache=True)
def _write_row(out: Float32Array, rec: FloatArray, dt: float, ox: float, oy: float, oz: float,
               c: float, s: float, yaw: float) -> None:
    """:func:`write_frame_features` for one detection (``out``: (C,), ``rec``: (13,))."""
    rx, ry, rz = rec[0] - ox, rec[1] - oy, rec[2] - oz
    out[0] = (c * rx + s * ry) / POS_SCALE_M
    out[1] = (c * ry - s * rx) / POS_SCALE_M
    out[2] = rz / POS_SCALE_M
    heading = rec[6] - yaw
    out[6] = np.sin(heading)
    out[7] = np.cos(heading)
    m0 = c * rec[7] + s * rec[8]
    m1 = c * rec[8] - s * rec[7]
    m2 = c * rec[9] + s * rec[10]
    m3 = c * rec[10] - s * rec[9]
    out[COL_MOTION_FLAG] = 1.0 if np.isfinite(m0) and np.isfinite(m1) else 0.0
    out[8] = (m0 if np.isfinite(m0) else 0.0) / VEL_SCALE_MPS
    out[9] = (m1 if np.isfinite(m1) else 0.0) / VEL_SCALE_MPS
    out[10] = (m2 if np.isfinite(m2) else 0.0) / ACC_SCALE_MPS2
    out[11] = (m3 if np.isfinite(m3) else 0.0) / ACC_SCALE_MPS2
    out[COL_DT] = dt


@numba.njit(cache=True)
def _reference_yaw_one(rec: FloatArray, valid: np.ndarray) -> float:
    """:func:`reference_yaw` of one history (``rec``: (T, 13), ``valid``: (T,))."""
    heading = rec[0, 6]
    sx, sy = rec[0, 7], rec[0, 8]
    detector_course = (np.isfinite(sx) and np.isfinite(sy)
                       and np.hypot(sx, sy) >= COURSE_MIN_SPEED_MPS)
    last = len(valid) - 1  # the oldest valid slot (argmax of the reversed mask: T - 1 if none)
    for j in range(len(valid) - 1, -1, -1):
        if valid[j]:
            last = j
            break
    shx, shy = rec[0, 0] - rec[last, 0], rec[0, 1] - rec[last, 1]
    moved = np.hypot(shx, shy) >= COURSE_MIN_DISPLACEMENT_M
    cx, cy = (sx, sy) if detector_course else (shx, shy)
    along = np.cos(heading) * cx + np.sin(heading) * cy
    yaw = heading + np.pi if (detector_course or moved) and along < 0.0 else heading
    return (yaw + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True)
def history_frame_features(
    hist_static: Float32Array, hist_rec: FloatArray, hist_time: FloatArray,
    hist_valid: np.ndarray, t_eff: int, t_now: float,
) -> tuple[Float32Array, Float32Array, FloatArray, FloatArray]:
    """The tracker's history features at query time ``t_now``, in each track's reference frame.

    Equals, on the first ``t_eff`` slots: origin = the slot-0 detection's position,
    ``yaw = reference_yaw(hist_rec, hist_valid)``, ``dt = where(valid, hist_time - t_now, 0)``,
    ``feats = hist_static`` completed by :func:`write_frame_features` with those, and zero rows
    for invalid slots.

    Args:
        hist_static: (M, T, C) frame-free features (:func:`frame_free_features`).
        hist_rec: (M, T, 13) world-frame records, most recent first.
        hist_time: (M, T) detection times, seconds.
        hist_valid: (M, T) bool; slot 0 must be valid.
        t_eff: slots to use (<= T).
        t_now: query time, seconds.

    Returns:
        (M, t_eff, C) float32 features, (M, t_eff) float32 time offsets (0 where invalid),
        (M, 3) origins and (M,) reference yaws.
    """
    m, c_dim = hist_static.shape[0], hist_static.shape[2]
    feats = np.zeros((m, t_eff, c_dim), np.float32)
    dt = np.zeros((m, t_eff), np.float32)
    origin = np.empty((m, 3))
    yaw = np.empty(m)
    for i in range(m):
        y = _reference_yaw_one(hist_rec[i, :t_eff], hist_valid[i, :t_eff])
        yaw[i] = y
        ox, oy, oz = hist_rec[i, 0, 0], hist_rec[i, 0, 1], hist_rec[i, 0, 2]
        origin[i, 0], origin[i, 1], origin[i, 2] = ox, oy, oz
        c, s = np.cos(y), np.sin(y)
        for j in range(t_eff):
            if not hist_valid[i, j]:
                continue
            d = hist_time[i, j] - t_now
            dt[i, j] = d
            feats[i, j] = hist_static[i, j]
            _write_row(feats[i, j], hist_rec[i, j], d, ox, oy, oz, c, s, y)
    return feats, dt, origin, yaw


@numba.njit(cache=True)
def pair_frame_features(static: Float32Array, rec: FloatArray, cols: np.ndarray,
                        rows: np.ndarray, dt: float, origin: FloatArray,
                        yaw: FloatArray) -> Float32Array:
    """Features of context pairs: detection ``cols[p]`` in the frame of track ``rows[p]``.

    Equals ``out = static[cols]`` completed by ``write_frame_features(out, rec[cols],
    full(P, dt), origin[rows], yaw[rows])``.

    Args:
        static: (N, C) frame-free features of the frame's detections.
        rec: (N, 13) their world-frame records.
        cols: (P,) detection of each pair.
        rows: (P,) track of each pair.
        dt: detection time minus the tracks' query time, seconds.
        origin: (M, 3) the tracks' reference points.
        yaw: (M,) the tracks' reference yaws.

    Returns:
        (P, C) float32 features.
    """
    out = np.empty((len(cols), static.shape[1]), np.float32)
    for p in range(len(cols)):
        i, j = rows[p], cols[p]
        out[p] = static[j]
        y = yaw[i]
        _write_row(out[p], rec[j], dt, origin[i, 0], origin[i, 1], origin[i, 2], np.cos(y),
                   np.sin(y), y)
    return out


@numba.njit(cache=True)
def frame_free_rows(records: FloatArray, appearance: Float32Array) -> Float32Array:
    """:func:`frame_free_features` of (N, 13) records, compiled (one pass over the rows).

    Args:
        records: (N, 13) world-frame detection records.
        appearance: (N, F) float32 embeddings, NaN rows where absent (F may be 0).

    Returns:
        (N, BASE_DIM + F) float32 features (the frame columns 0).
    """
    n, f = records.shape[0], appearance.shape[1]
    out = np.zeros((n, BASE_DIM + f), np.float32)
    for i in range(n):
        for c in range(3, 6):
            v = records[i, c]
            out[i, c] = np.log(v if v >= 1e-3 or np.isnan(v) else 1e-3)
        out[i, 14] = records[i, 12]
        t = min(max(int(records[i, 11]), 0), NUM_TYPES - 1)
        out[i, 15 + t] = 1.0
        if f:
            present = True
            for c in range(f):
                if not np.isfinite(appearance[i, c]):
                    present = False
            if present:
                out[i, COL_APPEARANCE_FLAG] = 1.0
                out[i, BASE_DIM:] = appearance[i]
    return out


@numba.njit(cache=True)
def states_to_world_rows(states_ref: FloatArray, origin_world: FloatArray,
                         yaw_ref_rad: FloatArray) -> FloatArray:
    """:func:`states_to_world` of (M, 6) states, compiled.

    Args:
        states_ref: (M, 6) reference-frame states.
        origin_world: (M, 2 or 3) reference points.
        yaw_ref_rad: (M,) world yaw of the reference frames.

    Returns:
        (M, 6) world-frame states.
    """
    out = np.empty((states_ref.shape[0], 6))
    for i in range(states_ref.shape[0]):
        c, s = np.cos(yaw_ref_rad[i]), np.sin(yaw_ref_rad[i])
        for k in range(0, 6, 2):
            x, y = states_ref[i, k], states_ref[i, k + 1]
            out[i, k] = c * x - s * y
            out[i, k + 1] = s * x + c * y
        out[i, 0] += origin_world[i, 0]
        out[i, 1] += origin_world[i, 1]
    return out
