"""Training samples for STT from any labelled dataset folder (paper §III-C, DESIGN §7).

1. **Generic matcher.** Per frame, detections are associated to ground-truth boxes by a gated
   Hungarian assignment of the same type (:func:`sttrack.tracking.association.assign`), on BEV
   centre distance (gate per class) or on 3D IoU. Only the public tables are read — never the
   simulator's ``sim_`` columns — so any labelled folder (simulated, or converted from WOD) trains.
2. **Samples.** For every gt track and frame t (every ``frame_stride``-th frame) whose track had an
   associated detection in the ``max_gap_frames + 1`` frames before t:

   - the **history**: the track's last T associated detections before t (gaps allowed), most
     recent first, as rows of the segment's detection records;
   - the **context set**: at most K detections of frame t (of the same type) within
     ``context_radius_m`` of the gt position at t, nearest first, labelled 1 if the matcher gave
     it to this track, else 0 (other objects, false positives; all 0 when the object was missed);
   - the **targets**: the gt states ``[x, y, vx, vy, ax, ay]`` at t and t-1 in the world frame
     (NaN where unknown, e.g. no box at t-1 or null speed).

   The query time is ``tau = t - 1``; the reference frame of the sample (see
   :mod:`sttrack.model.features`) has its origin at the most recent history detection and its x
   axis from that detection's heading and the track's course
   (:func:`~sttrack.model.features.reference_yaw`, computed per batch from the history, exactly
   as the tracker computes it): nothing of a sample depends on the ego's yaw.
3. **Compact, cached, streaming.** A segment's samples are index arrays into its world-frame
   detection records (a few hundred bytes per sample), saved per segment as ``.npz`` in a cache
   folder keyed by the config and the input files; features are computed per batch
   (:func:`make_batch`) with the same function inference uses. Everything is deterministic.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from sttrack.data.io import DatasetFolder, Segment, atomic_path
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.geometry.iou import iou_3d
from sttrack.geometry.transforms import pose_yaw, wrap_angle
from sttrack.model.features import (
    WORLD_DIM,
    detection_features,
    drop_optional,
    reference_yaw,
    states_to_reference,
    world_records,
)
from sttrack.tracking.association import assign
from sttrack.tracking.base import valid_detections
from sttrack.types import FloatArray, FrozenConfig, ObjectType

CACHE_VERSION = 3  # 3: no ego yaw (the reference frame comes from the track)


@dataclasses.dataclass(frozen=True)
class SampleConfig(FrozenConfig):
    """How samples are built.

    Attributes:
        track_length: T, history detections per sample.
        context_size: K, context detections per sample.
        context_radius_m: d, context detections lie within this BEV distance of the gt at t.
        max_gap_frames: most frames without a detection between the history and t.
        matcher: ``"center"`` (BEV centre distance) or ``"iou"`` (3D IoU).
        match_distance_m: centre-distance gate for vehicles, pedestrians, cyclists.
        match_min_iou: IoU gate of the ``iou`` matcher.
        frame_stride: use every n-th frame as a sample time t.
        same_type_context: only detections of the track's type enter its context.
        false_tracks: also sample tracks of false positives: chains of detections the matcher
            left unmatched (ghosts, duplicates, clutter that happens to line up), linked frame to
            frame. Their context detections are all labelled 0 except the chain's own next
            detection, and they have no state targets, so the model learns that a false track's
            query must not take a real object's detection (and that it ends).
        false_link_m: a chain continues with an unmatched detection of the same type within this
            distance (vehicle, pedestrian, cyclist) of its last detection moved by that
            detection's own velocity estimate, at most ``max_gap_frames`` frames later.
    """

    track_length: int = 10
    context_size: int = 20
    context_radius_m: float = 6.0
    max_gap_frames: int = 5
    matcher: str = "center"
    match_distance_m: tuple[float, float, float] = (2.0, 1.0, 1.5)
    match_min_iou: float = 0.1
    frame_stride: int = 1
    same_type_context: bool = True
    false_tracks: bool = True
    false_link_m: tuple[float, float, float] = (1.0, 0.5, 0.75)

    def __post_init__(self) -> None:
        if self.matcher not in ("center", "iou"):
            raise ValueError("matcher must be 'center' or 'iou'")
        if self.track_length < 1 or self.context_size < 1 or self.frame_stride < 1:
            raise ValueError("track_length, context_size and frame_stride must be >= 1")
        if self.context_radius_m <= 0 or self.max_gap_frames < 0:
            raise ValueError("context_radius_m must be > 0 and max_gap_frames >= 0")
        if min(self.match_distance_m) <= 0 or min(self.false_link_m) <= 0:
            raise ValueError("match_distance_m and false_link_m must be > 0")


@dataclasses.dataclass(frozen=True, eq=False)
class SampleSet:
    """Samples of one or more segments (struct-of-arrays; S samples over N detection rows).

    Attributes:
        records: (N, 13) world-frame detection records (:func:`~sttrack.model.features.world_records`).
        appearance: (N, F) float32 embeddings, NaN rows where absent.
        det_time_s: (N,) detection times, seconds from the segment start.
        hist: (S, T) int64 history rows, most recent first, -1 for padding.
        ctx: (S, K) int64 context rows, nearest first, -1 for padding.
        ctx_label: (S, K) bool, the track's own detection.
        tau_s: (S,) query times (frame t-1), seconds from the segment start.
        t_s: (S,) times of frame t.
        target_t: (S, 6) world-frame gt state at t.
        target_prev: (S, 6) world-frame gt state at t-1 (NaN where unknown).
        types: (S,) int8 object type of the track.
    """

    records: FloatArray
    appearance: np.ndarray
    det_time_s: FloatArray
    hist: np.ndarray
    ctx: np.ndarray
    ctx_label: np.ndarray
    tau_s: FloatArray
    t_s: FloatArray
    target_t: FloatArray
    target_prev: FloatArray
    types: np.ndarray

    _DET_FIELDS = ("records", "appearance", "det_time_s")

    def __len__(self) -> int:
        return len(self.hist)

    @classmethod
    def empty(cls, track_length: int, context_size: int, appearance_dim: int) -> SampleSet:
        """No samples."""
        return cls(np.zeros((0, WORLD_DIM)), np.zeros((0, appearance_dim), np.float32),
                   np.zeros(0), np.zeros((0, track_length), np.int64),
                   np.zeros((0, context_size), np.int64), np.zeros((0, context_size), bool),
                   np.zeros(0), np.zeros(0), np.zeros((0, 6)), np.zeros((0, 6)),
                   np.zeros(0, np.int8))

    @classmethod
    def concat(cls, parts: list[SampleSet]) -> SampleSet:
        """Joins sample sets (detection rows are re-indexed)."""
        if len(parts) == 1:
            return parts[0]
        offsets = np.cumsum([0] + [len(p.records) for p in parts[:-1]])
        values: dict[str, np.ndarray] = {}
        for f in dataclasses.fields(cls):
            arrays = [getattr(p, f.name) for p in parts]
            if f.name in ("hist", "ctx"):
                arrays = [np.where(a >= 0, a + o, -1) for a, o in zip(arrays, offsets, strict=True)]
            values[f.name] = np.concatenate(arrays, axis=0)
        return cls(**values)

    def save(self, path: Path) -> None:
        """Writes the set as ``.npz`` atomically."""
        with atomic_path(path, suffix=".npz") as tmp:  # np.savez appends .npz to other names
            np.savez(tmp, **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)})

    @classmethod
    def load(cls, path: Path) -> SampleSet:
        """Reads a set written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            return cls(**{f.name: z[f.name] for f in dataclasses.fields(cls)})


def _world(poses: FloatArray, frame: np.ndarray, boxes: FloatArray, speed: FloatArray,
           accel: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Maps rows of many frames to the world frame, each with its own frame's pose."""
    pose = poses[frame]
    boxes_w = boxes.copy()
    boxes_w[:, :3] = np.einsum("nij,nj->ni", pose[:, :3, :3], boxes[:, :3]) + pose[:, :3, 3]
    yaw = pose_yaw(pose)
    boxes_w[:, 6] = wrap_angle(boxes[:, 6] + yaw)
    c, s = np.cos(yaw), np.sin(yaw)

    def rot(v: FloatArray) -> FloatArray:
        return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)

    return boxes_w, rot(speed), rot(accel)


def match_detections(segment: Segment, config: SampleConfig) -> np.ndarray:
    """The generic matcher: per frame, a gated same-type Hungarian assignment.

    Args:
        segment: a labelled segment.
        config: matcher settings.

    Returns:
        (L,) for each label row, the matched detection row, or -1.
    """
    labels, det = segment.labels, segment.detections
    assert labels is not None
    out = np.full(len(labels), -1, np.int64)
    usable = valid_detections(det)
    lb = labels.frame_bounds(segment.timestamps_micros)
    db = det.frame_bounds(segment.timestamps_micros)
    gates = np.full(max(int(t) for t in ObjectType) + 1, config.match_distance_m[0])
    gates[int(ObjectType.PEDESTRIAN)] = config.match_distance_m[1]
    gates[int(ObjectType.CYCLIST)] = config.match_distance_m[2]
    for f in range(len(segment.timestamps_micros)):
        li = np.arange(lb[f], lb[f + 1])
        di = np.arange(db[f], db[f + 1])
        di = di[usable[di]]
        if len(li) == 0 or len(di) == 0:
            continue
        lbox, dbox = labels.boxes[li], det.boxes[di]
        gate: np.ndarray | float
        if config.matcher == "center":
            cost = np.hypot(lbox[:, None, 0] - dbox[None, :, 0], lbox[:, None, 1] - dbox[None, :, 1])
            gate = gates[labels.types[li].astype(np.int64)][:, None]
        else:
            cost = 1.0 - iou_3d(lbox, dbox)
            gate = 1.0 - config.match_min_iou
        a = assign(cost, labels.types[li], det.types[di], gate)
        out[li[a.tracks]] = di[a.detections]
    return out


def build_samples(segment: Segment, config: SampleConfig) -> SampleSet:
    """Builds every sample of one labelled segment (see the module docstring).

    Args:
        segment: the segment (with labels).
        config: sample settings.

    Returns:
        The samples, in (track, frame) order.
    """
    if segment.labels is None:
        raise InputError("training needs labels; this segment has none", path=segment.name)
    labels, det = segment.labels, segment.detections
    ts = segment.timestamps_micros
    n_frames = len(ts)
    time_s = (ts - ts[0]) / 1e6 if n_frames else np.zeros(0)
    poses = segment.world_from_vehicle
    t_len, k = config.track_length, config.context_size
    appearance_dim = 0 if det.features is None else det.features.shape[1]

    det_frame = np.searchsorted(ts, det.timestamps_micros)
    det_boxes_w, det_speed_w, det_accel_w = _world(poses, det_frame, det.boxes, det.speed, det.accel)
    scores = det.scores if det.scores is not None else np.ones(len(det), np.float32)
    records = world_records(det_boxes_w, det_speed_w, det_accel_w, det.types, scores)
    appearance = (det.features if det.features is not None
                  else np.zeros((len(det), 0), np.float32)).astype(np.float32)
    det_time = time_s[det_frame] if len(det) else np.zeros(0)

    lab_frame = np.searchsorted(ts, labels.timestamps_micros)
    lab_boxes_w, lab_speed_w, lab_accel_w = _world(poses, lab_frame, labels.boxes, labels.speed,
                                                   labels.accel)
    gt_state = np.concatenate([lab_boxes_w[:, :2], lab_speed_w, lab_accel_w], axis=1)
    det_of_label = match_detections(segment, config)

    assert labels.object_ids is not None
    ids, track_of_label = np.unique(labels.object_ids.astype(str), return_inverse=True)
    n_tracks = len(ids)
    grid_label = np.full((n_tracks, n_frames), -1, np.int64)
    grid_label[track_of_label, lab_frame] = np.arange(len(labels))
    grid_det = np.full((n_tracks, n_frames), -1, np.int64)
    grid_det[track_of_label, lab_frame] = det_of_label
    has = grid_det >= 0
    count_before: np.ndarray = np.cumsum(has, axis=1) - has  # associated frames in [0, f)
    flat_track, flat_frame = np.nonzero(has)  # sorted by track, then frame
    flat_det = grid_det[flat_track, flat_frame]
    start = np.searchsorted(flat_track, np.arange(n_tracks))

    m, t = np.nonzero(grid_label >= 0)
    keep = (t >= 1) & (t % config.frame_stride == 0)
    m, t = m[keep], t[keep]
    n_before: np.ndarray = count_before[m, t]
    m, t, n_before = m[n_before > 0], t[n_before > 0], n_before[n_before > 0]
    latest = start[m] + n_before - 1
    keep = (t - 1 - flat_frame[latest]) <= config.max_gap_frames
    m, t, latest = m[keep], t[keep], latest[keep]
    s = len(m)
    if s == 0:
        return dataclasses.replace(SampleSet.empty(t_len, k, appearance_dim), records=records,
                                   appearance=appearance, det_time_s=det_time)
    pos = latest[:, None] - np.arange(t_len)[None, :]
    hist_ok = pos >= start[m][:, None]
    hist = np.where(hist_ok, flat_det[np.where(hist_ok, pos, 0)], -1)

    lab_t = grid_label[m, t]
    lab_prev = grid_label[m, t - 1]
    target_prev = np.where((lab_prev >= 0)[:, None], gt_state[np.maximum(lab_prev, 0)], np.nan)
    own = grid_det[m, t]

    usable = valid_detections(det)
    db = det.frame_bounds(ts)
    ctx = _contexts(labels.boxes[lab_t, :2], labels.types[lab_t], t, det.boxes[:, :2], det.types,
                    usable, db, config)
    ctx_label = (ctx >= 0) & (ctx == own[:, None])
    target_t = gt_state[lab_t]
    types = labels.types[lab_t].astype(np.int8)
    tau_s, t_s = time_s[t - 1], time_s[t]

    if config.false_tracks:
        matched = np.zeros(len(det), bool)
        matched[det_of_label[det_of_label >= 0]] = True
        f_hist, f_ctx, f_own, f_t = _false_track_samples(
            det_frame, det_boxes_w, det_speed_w, det.types, usable, matched, db, time_s, config)
        if len(f_t):
            f_label = (f_ctx >= 0) & (f_ctx == f_own[:, None])
            nan6 = np.full((len(f_t), 6), np.nan)
            hist = np.concatenate([hist, f_hist])
            ctx = np.concatenate([ctx, f_ctx])
            ctx_label = np.concatenate([ctx_label, f_label])
            target_t = np.concatenate([target_t, nan6])
            target_prev = np.concatenate([target_prev, nan6])
            types = np.concatenate([types, det.types[f_hist[:, 0]].astype(np.int8)])
            tau_s = np.concatenate([tau_s, time_s[f_t - 1]])
            t_s = np.concatenate([t_s, time_s[f_t]])

    return SampleSet(
        records=records, appearance=appearance, det_time_s=det_time,
        hist=hist, ctx=ctx, ctx_label=ctx_label,
        tau_s=tau_s, t_s=t_s,
        target_t=target_t, target_prev=target_prev, types=types,
    )


def _contexts(centre_xy: FloatArray, centre_types: np.ndarray, t: np.ndarray,
              det_xy: FloatArray, det_types: np.ndarray, usable: np.ndarray, db: np.ndarray,
              config: SampleConfig) -> np.ndarray:
    """(S, K) context rows of S samples, -1 padded.

    The usable detections of each sample's frame ``t`` (of its type with ``same_type_context``)
    within ``context_radius_m`` of its centre, nearest first (ties by row). ``centre_xy`` and
    ``det_xy`` are in one frame; ``db`` holds the detections' per-frame row bounds.
    """
    s, k = len(t), config.context_size
    ctx = np.full((s, k), -1, np.int64)
    order = np.argsort(t, kind="stable")
    frames, first = np.unique(t[order], return_index=True)
    bounds = np.append(first, s)
    for j, f in enumerate(frames):
        rows = order[bounds[j]:bounds[j + 1]]
        di = np.arange(db[f], db[f + 1])
        di = di[usable[di]]
        if len(di) == 0:
            continue
        xy = centre_xy[rows]
        dist = np.hypot(xy[:, None, 0] - det_xy[di][None, :, 0],
                        xy[:, None, 1] - det_xy[di][None, :, 1])
        ok = dist < config.context_radius_m
        if config.same_type_context:
            ok &= centre_types[rows][:, None] == det_types[di][None, :]
        dist = np.where(ok, dist, np.inf)
        nearest = np.argsort(dist, axis=1, kind="stable")[:, :k]
        picked = np.take_along_axis(ok, nearest, axis=1)
        ctx[rows, :nearest.shape[1]] = np.where(picked, di[nearest], -1)
    return ctx


def _false_track_samples(det_frame: np.ndarray, boxes_w: FloatArray, speed_w: FloatArray,
                         types: np.ndarray, usable: np.ndarray, matched: np.ndarray,
                         db: np.ndarray, time_s: FloatArray,
                         config: SampleConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                        np.ndarray]:
    """Samples of chains of unmatched detections (``SampleConfig.false_tracks``).

    Chains are linked frame by frame by a gated same-type assignment on the world-frame distance
    between a chain's last detection moved by its own velocity estimate and the new detection.
    Every chain detection after the first is a sample time t (the chain's earlier detections are
    the history, the detection at t its own); so is the frame after the chain's last detection
    (no own detection: all context labels 0). Contexts are the same-type detections of frame t
    within ``context_radius_m`` of the chain's position at t (its own detection, or its last one
    moved by its velocity), nearest first.

    Returns:
        (S, T) history rows, (S, K) context rows, (S,) own detection row (-1: none), (S,) frames t.
    """
    t_len, k = config.track_length, config.context_size
    n_frames = len(time_s)
    gates = np.full(max(int(t) for t in ObjectType) + 1, config.false_link_m[0])
    gates[int(ObjectType.PEDESTRIAN)] = config.false_link_m[1]
    gates[int(ObjectType.CYCLIST)] = config.false_link_m[2]
    free = usable & ~matched
    chain_of = np.full(len(det_frame), -1, np.int64)
    last_row: list[int] = []  # per chain: its latest detection row
    for f in range(n_frames):
        rows = np.arange(db[f], db[f + 1])
        rows = rows[free[rows]]
        if len(rows) == 0:
            continue
        live = [c for c, r in enumerate(last_row)
                if 0 < f - det_frame[r] <= config.max_gap_frames + 1]
        if live:
            lr = np.asarray([last_row[c] for c in live])
            dt = (time_s[f] - time_s[det_frame[lr]])[:, None]
            px = boxes_w[lr, 0][:, None] + speed_w[lr, 0][:, None] * dt
            py = boxes_w[lr, 1][:, None] + speed_w[lr, 1][:, None] * dt
            cost = np.hypot(px - boxes_w[rows, 0][None, :], py - boxes_w[rows, 1][None, :])
            a = assign(cost, types[lr], types[rows], gates[types[lr].astype(np.int64)][:, None])
            for ci, di in zip(a.tracks, a.detections, strict=True):
                chain_of[rows[di]] = live[ci]
                last_row[live[ci]] = int(rows[di])
        for r in rows[chain_of[rows] < 0]:
            chain_of[r] = len(last_row)
            last_row.append(int(r))
    empty = (np.zeros((0, t_len), np.int64), np.zeros((0, k), np.int64), np.zeros(0, np.int64),
             np.zeros(0, np.int64))
    in_chain = np.nonzero(chain_of >= 0)[0]
    if len(in_chain) == 0:
        return empty
    order = in_chain[np.lexsort((det_frame[in_chain], chain_of[in_chain]))]
    chains = chain_of[order]
    first = np.r_[True, chains[1:] != chains[:-1]]
    last = np.r_[chains[1:] != chains[:-1], True]
    # samples with an own detection: every chain detection but the first
    pos_with = np.nonzero(~first)[0]
    # the frame after each chain's last detection (a chain of >= 2 detections only)
    pos_end = np.nonzero(last & ~first)[0]
    pos_end = pos_end[det_frame[order[pos_end]] + 1 < n_frames]
    latest = np.concatenate([pos_with - 1, pos_end])
    own = np.concatenate([order[pos_with], np.full(len(pos_end), -1, np.int64)])
    t = np.concatenate([det_frame[order[pos_with]], det_frame[order[pos_end]] + 1])
    if len(t) == 0:
        return empty
    start = np.searchsorted(chains, chains[latest])  # first position of each sample's chain
    pos = latest[:, None] - np.arange(t_len)[None, :]
    ok = pos >= start[:, None]
    hist = np.where(ok, order[np.where(ok, pos, 0)], -1)
    ref = hist[:, 0]
    dt = time_s[t] - time_s[det_frame[ref]]
    centre = np.where((own >= 0)[:, None], boxes_w[np.maximum(own, 0), :2],
                      boxes_w[ref, :2] + speed_w[ref] * dt[:, None])
    ctx = _contexts(centre, types[ref], t, boxes_w[:, :2], types, usable, db, config)
    keep = (ctx >= 0).any(axis=1)  # (an own detection is always in its context)
    return hist[keep], ctx[keep], own[keep], t[keep]


def make_batch(samples: SampleSet, index: np.ndarray, drop_appearance: np.ndarray | None = None,
               drop_motion: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Features and reference-frame targets of some samples (numpy; the loop converts to torch).

    Args:
        samples: the sample set.
        index: (B,) samples to take.
        drop_appearance: (B,) bool, drop these samples' appearance embeddings (feature dropout).
        drop_motion: (B,) bool, drop these samples' detector velocity/acceleration.

    Returns:
        ``hist_features`` (B, T, C) float32, ``hist_valid`` (B, T) bool, ``hist_dt`` (B, T)
        float32, ``ctx_features`` (B, K, C), ``ctx_valid`` (B, K), ``ctx_label`` (B, K) float32,
        ``target_t`` (B, 6) float32 and ``target_prev`` (B, 6) float32 in the reference frame,
        ``types`` (B,) int8.
    """
    hist = samples.hist[index]
    ctx = samples.ctx[index]
    tau = samples.tau_s[index]
    origin = samples.records[hist[:, 0], :3]
    hist_valid_rows = hist >= 0
    hist_rec = samples.records[np.where(hist_valid_rows, hist, 0)]
    if drop_motion is not None and np.any(drop_motion):
        # the frame of a sample whose motion is dropped is the one inference would build from
        # detections without velocity
        hist_rec[drop_motion, :, 7:11] = np.nan
    yaw = reference_yaw(hist_rec, hist_valid_rows)

    def features(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        valid = rows >= 0
        r = np.where(valid, rows, 0)
        dt = (samples.det_time_s[r] - tau[:, None]).astype(np.float32)
        feats = detection_features(samples.records[r], samples.appearance[r], dt,
                                   origin[:, None, :], yaw[:, None])
        feats[~valid] = 0.0
        dt[~valid] = 0.0
        return feats, valid, dt

    hist_f, hist_valid, hist_dt = features(hist)
    ctx_f, ctx_valid, _ = features(ctx)
    if drop_appearance is not None or drop_motion is not None:
        b = len(index)
        da = np.zeros(b, bool) if drop_appearance is None else drop_appearance
        dm = np.zeros(b, bool) if drop_motion is None else drop_motion
        hist_f = drop_optional(hist_f, da, dm)
        ctx_f = drop_optional(ctx_f, da, dm)
    return {
        "hist_features": hist_f,
        "hist_valid": hist_valid,
        "hist_dt": hist_dt,
        "ctx_features": ctx_f,
        "ctx_valid": ctx_valid,
        "ctx_label": samples.ctx_label[index].astype(np.float32),
        "target_t": states_to_reference(samples.target_t[index], origin, yaw).astype(np.float32),
        "target_prev": states_to_reference(samples.target_prev[index], origin, yaw
                                           ).astype(np.float32),
        "types": samples.types[index],
    }


class SampleCache:
    """Builds each segment's samples once and keeps them as ``.npz`` files in a folder.

    The file name holds a hash of the sample config and of the segment's input files (path, size,
    modification time), so a changed dataset or config never reads stale samples.

    Args:
        data_dir: the labelled dataset folder.
        cache_dir: where the ``.npz`` files go (created).
        config: sample settings.
    """

    def __init__(self, data_dir: str | Path, cache_dir: str | Path, config: SampleConfig) -> None:
        self.folder = DatasetFolder(data_dir)
        self.cache_dir = Path(cache_dir)
        self.config = config

    def _key(self, name: str) -> str:
        parts: list[object] = [CACHE_VERSION, self.config.to_dict()]
        for kind in (TableKind.LABELS, TableKind.DETECTIONS, TableKind.POSES):
            p = self.folder.path(kind, name)
            st = p.stat() if p.exists() else None
            parts.append([str(p.resolve()), st.st_size if st else -1, st.st_mtime_ns if st else -1])
        return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]

    def path(self, name: str) -> Path:
        """The cache file of one segment."""
        return self.cache_dir / f"{name}-{self._key(name)}.npz"

    def get(self, name: str) -> SampleSet:
        """The samples of one segment, built (and cached) on first use."""
        path = self.path(name)
        if path.exists():
            try:
                return SampleSet.load(path)
            except (OSError, ValueError, KeyError):
                path.unlink(missing_ok=True)  # damaged cache file: rebuild it
        samples = build_samples(self.folder.read_segment(name), self.config)
        samples.save(path)
        return samples
