"""Realism statistics of a labelled dataset folder (issue 2 item 5; the targets of DESIGN §6).

Ground truth (boxes with at least one lidar point, as the evaluator keeps them): boxes per frame,
fraction static (speed < 0.2 m/s), speed and |acceleration| quantiles of moving boxes, the share of
moving boxes with |a| > 0.5 m/s², the LEVEL_2 share, and self-consistency of the labels (central
finite differences of world-frame centres through the poses against the speed labels, and of
the speeds against the acceleration labels).

The shape of the world (issue 11), on the same boxes: the share of boxes (all, and moving above
1 m/s) whose heading is >= 10° from the nearest of the ego's axes (0°, 90°, 180°, 270°, vehicle
frame); the share of moving (> 1 m/s) boxes turning at >= 0.15 rad/s (world-frame heading
difference over +-2 frames of the same object, where both exist) and with a lateral acceleration
``|v x a| / |v| >= 1 m/s²``; the share of moving (> 0.2 m/s) boxes with ``|a| > 0.3 m/s²``; the
share of segments whose ego yaw changes by >= 30° (max - min of the unwrapped yaw). Labels against
the truth where the simulator's ``sim_true_*`` columns exist: mean ``|v - v_true|`` and
``|a - a_true|`` (all, static and moving by the true speed); and the median of ``|(p(t + 0.5 s) -
p(t - 0.5 s)) / 1 s - v(t)|`` over the world-frame labelled centres (every label row).

Detector (needs detections): per class, detections are matched to ground truth per frame by the
Hungarian algorithm on 3D IoU with the evaluator's thresholds (vehicle 0.7, pedestrian and
cyclist 0.5, DESIGN §5); recall by range bin and by level, false positives per frame above score
thresholds, the false share of detections with score >= 0.5, and a score-vs-IoU table (each
detection's best IoU with a same-class box). Error statistics pair each detection with its source
object: through the simulator's ``sim_object_id`` where present, else through the IoU matching:
centre error by range bin, lag-1 autocorrelation of centre errors (along the object's axes,
consecutive frames of the same object), heading-flip rate (|heading error| > 90°), the
detector's own velocity / acceleration errors for static and moving objects, and the cosine
similarity of appearance embeddings for the same object in consecutive frames vs. different
objects of the same class in one frame.

All counts are sums over segments, so the statistics of shards merge exactly.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.errors import InputError
from sttrack.geometry.iou import iou_3d
from sttrack.geometry.transforms import pose_yaw, wrap_angle
from sttrack.types import ObjectType

CLASSES: tuple[ObjectType, ...] = (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST)
IOU_THRESHOLD = {ObjectType.VEHICLE: 0.7, ObjectType.PEDESTRIAN: 0.5, ObjectType.CYCLIST: 0.5}
"""The evaluator's match thresholds (DESIGN §5)."""
RANGE_BINS_M: tuple[tuple[float, float], ...] = ((0.0, 30.0), (30.0, 50.0), (50.0, 75.0))
SCORE_CUTS: tuple[float, ...] = (0.0, 0.3, 0.5, 0.7)
SCORE_BINS: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0001)
STATIC_SPEED_MPS = 0.2
ACCEL_MOVING_MPS2 = 0.5
LEVEL2_MAX_POINTS = 5
MOVING_FAST_MPS = 1.0
"""Moving-vehicle boxes of issue 11's shape statistics: labelled speed above this."""
OFF_AXIS_DEG = 10.0
TURN_RATE_RADPS = 0.15
TURN_HALF_FRAMES = 2
LATERAL_ACCEL_MPS2 = 1.0
ACCEL_MOVING_PED_MPS2 = 0.3
EGO_YAW_CHANGE_DEG = 30.0
FD_BASE_S = 1.0
"""Base of the long central difference of labelled centres (1 s: +-0.5 s)."""


def _bin_key(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}m"


class _Acc:
    """Sums and sample lists of one class (lists only for quantiles and correlations)."""

    def __init__(self) -> None:
        self.count: dict[str, float] = defaultdict(float)
        self.samples: dict[str, list[np.ndarray]] = defaultdict(list)

    def add(self, key: str, value: float) -> None:
        self.count[key] += float(value)

    def extend(self, key: str, values: np.ndarray) -> None:
        if len(values):
            self.samples[key].append(np.asarray(values, np.float64))

    def values(self, key: str) -> np.ndarray:
        parts = self.samples.get(key)
        return np.concatenate(parts) if parts else np.zeros(0)


def _quantiles(values: np.ndarray, qs: tuple[float, ...] = (0.5, 0.9, 0.99)) -> dict[str, float]:
    if len(values) == 0:
        return {f"p{int(q * 100)}": float("nan") for q in qs}
    return {f"p{int(q * 100)}": float(np.quantile(values, q)) for q in qs}


def _ratio(num: float, den: float) -> float:
    return float(num / den) if den > 0 else float("nan")


def _levels(labels: BoxTable) -> np.ndarray:
    assert labels.num_lidar_points is not None and labels.difficulty is not None
    derived = np.where(labels.num_lidar_points <= LEVEL2_MAX_POINTS, 2, 1)
    return np.where(labels.difficulty > 0, labels.difficulty, derived).astype(np.int8)


def _neighbour(keys_sorted: np.ndarray, order: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Row index of each wanted (object, frame) key, or -1 where there is none."""
    pos = np.clip(np.searchsorted(keys_sorted, want), 0, max(len(keys_sorted) - 1, 0))
    hit = keys_sorted[pos] == want if len(keys_sorted) else np.zeros(len(want), bool)
    return np.where(hit, order[pos], -1)


def _world_motion(seg: Segment, acc: dict[ObjectType, _Acc], keep: np.ndarray) -> None:
    """World-frame motion of the labels: self-consistency and the shape of the motion.

    Args:
        seg: a labelled segment.
        acc: per-class accumulators.
        keep: (N,) bool over label rows: the boxes counted by the shape and label-error
            statistics (those with lidar points); their neighbours in time may be any label
            row of the same object. The finite-difference checks use every row.
    """
    lab = seg.labels
    assert lab is not None and lab.object_ids is not None
    frame = np.searchsorted(seg.timestamps_micros, lab.timestamps_micros)
    poses = seg.world_from_vehicle[frame]
    yaw = pose_yaw(poses)
    c, s = np.cos(yaw), np.sin(yaw)
    xy = np.einsum("nij,nj->ni", poses[:, :2, :2], lab.boxes[:, :2]) + poses[:, :2, 3]
    v = np.stack([c * lab.speed[:, 0] - s * lab.speed[:, 1], s * lab.speed[:, 0] + c * lab.speed[:, 1]], 1)
    a = np.stack([c * lab.accel[:, 0] - s * lab.accel[:, 1], s * lab.accel[:, 0] + c * lab.accel[:, 1]], 1)
    heading = yaw + lab.boxes[:, 6]
    t_s = seg.timestamps_micros[frame] * 1e-6
    _, code = np.unique(lab.object_ids.astype(str), return_inverse=True)
    stride = len(seg.timestamps_micros) + 1
    keys = code.astype(np.int64) * stride + frame
    order = np.argsort(keys, kind="stable")
    keys_sorted = keys[order]

    def both(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        before = _neighbour(keys_sorted, order, keys - k)
        after = _neighbour(keys_sorted, order, keys + k)
        # keys of another object's frames must not be taken for this one's
        ok = (before >= 0) & (after >= 0) & (frame >= k) & (frame + k < stride - 1)
        mid = np.flatnonzero(ok)
        return mid, before[mid], after[mid]

    # central differences over +-1 frame: positions vs speeds, speeds vs accelerations
    mid, before, after = both(1)
    dt = (t_s[after] - t_s[before])[:, None]
    v_fd = (xy[after] - xy[before]) / dt
    a_fd = (v[after] - v[before]) / dt
    e_v = np.linalg.norm(v_fd - v[mid], axis=1)
    e_a = np.linalg.norm(a_fd - a[mid], axis=1)
    # the 1 s central difference of the labelled centres vs the labelled speed
    dt_frame = float(np.median(np.diff(seg.timestamps_micros))) * 1e-6 if len(seg) > 1 else 0.1
    mid1, before1, after1 = both(max(1, int(round(0.5 * FD_BASE_S / dt_frame))))
    v_fd1 = (xy[after1] - xy[before1]) / (t_s[after1] - t_s[before1])[:, None]
    e_v1 = np.linalg.norm(v_fd1 - v[mid1], axis=1)
    # turn rate: world-frame heading difference over +-TURN_HALF_FRAMES frames
    mid2, before2, after2 = both(TURN_HALF_FRAMES)
    rate = np.full(len(lab), np.nan)
    rate[mid2] = np.abs(wrap_angle(heading[after2] - heading[before2])) / (t_s[after2] - t_s[before2])

    speed = np.linalg.norm(lab.speed, axis=1)
    # lateral acceleration: the component of a perpendicular to v, |v x a| / |v|
    cross = lab.speed[:, 0] * lab.accel[:, 1] - lab.speed[:, 1] * lab.accel[:, 0]
    lateral = np.abs(cross) / np.maximum(speed, 1e-9)
    off = np.abs(lab.boxes[:, 6]) % (np.pi / 2)
    off_axis = np.minimum(off, np.pi / 2 - off) >= np.deg2rad(OFF_AXIS_DEG)
    moving1 = keep & (speed > MOVING_FAST_MPS)
    moving02 = keep & (speed > STATIC_SPEED_MPS)
    true_cols = ("sim_true_speed_x", "sim_true_speed_y", "sim_true_accel_x", "sim_true_accel_y")
    truth = all(k in lab.extra for k in true_cols)
    if truth:
        tv = np.stack([np.asarray(lab.extra[k], np.float64) for k in true_cols[:2]], 1)
        ta = np.stack([np.asarray(lab.extra[k], np.float64) for k in true_cols[2:]], 1)
        err_v = np.linalg.norm(lab.speed - tv, axis=1)
        err_a = np.linalg.norm(lab.accel - ta, axis=1)
        true_static = np.linalg.norm(tv, axis=1) < STATIC_SPEED_MPS
    for cls in CLASSES:
        m = lab.types == cls.value
        # the finite-difference checks use every label row (as before issue 11)
        acc[cls].extend("fd_speed_err", e_v[m[mid]])
        acc[cls].extend("fd_accel_err", e_a[m[mid]])
        acc[cls].extend("fd1s_speed_err", e_v1[m[mid1]])
        ac = acc[cls]
        ac.add("gt_off_axis", (keep & m & off_axis).sum())
        ac.add("gt_moving1", (moving1 & m).sum())
        ac.add("gt_moving1_off_axis", (moving1 & m & off_axis).sum())
        has_rate = moving1 & m & np.isfinite(rate)
        ac.add("gt_moving1_rate", has_rate.sum())
        ac.add("gt_moving1_turning", (has_rate & (rate >= TURN_RATE_RADPS)).sum())
        ac.add("gt_moving1_lateral", (moving1 & m & (lateral >= LATERAL_ACCEL_MPS2)).sum())
        ac.add("gt_moving02", (moving02 & m).sum())
        ac.add("gt_moving02_accel", (moving02 & m & (np.linalg.norm(lab.accel, axis=1)
                                                      > ACCEL_MOVING_PED_MPS2)).sum())
        if truth:
            for part, sel in (("all", keep & m), ("static", keep & m & true_static),
                              ("moving", keep & m & ~true_static)):
                ac.add(f"label_n_{part}", sel.sum())
                ac.add(f"label_v_{part}", err_v[sel].sum())
                ac.add(f"label_a_{part}", err_a[sel].sum())


def _ego_yaw_change_deg(seg: Segment) -> float:
    """Largest change of the ego's yaw within the segment (max - min of the unwrapped yaw)."""
    yaw = np.unwrap(pose_yaw(seg.world_from_vehicle))
    return float(np.rad2deg(yaw.max() - yaw.min())) if len(yaw) else 0.0


def _segment_stats(seg: Segment, acc: dict[ObjectType, _Acc], totals: dict[str, float],
                   overall: _Acc) -> None:
    lab = seg.labels
    if lab is None:
        raise InputError("stats need labels; the dataset folder has none", path=seg.name)
    det = seg.detections
    frames = len(seg)
    totals["frames"] += frames
    totals["segments"] += 1
    totals["detections"] += len(det)
    assert lab.num_lidar_points is not None and det.scores is not None
    keep = lab.num_lidar_points > 0
    _world_motion(seg, acc, keep)
    yaw_change = _ego_yaw_change_deg(seg)
    overall.extend("ego_yaw_change_deg", np.array([yaw_change]))
    overall.add("segments_ego_turn", yaw_change >= EGO_YAW_CHANGE_DEG)
    gt = lab.take(keep)
    levels = _levels(gt)
    g_range = np.hypot(gt.boxes[:, 0], gt.boxes[:, 1])
    g_speed = np.linalg.norm(gt.speed, axis=1)
    g_acc = np.linalg.norm(gt.accel, axis=1)
    for cls in CLASSES:
        m = gt.types == cls.value
        a = acc[cls]
        a.add("gt_boxes", m.sum())
        a.add("gt_static", (m & (g_speed < STATIC_SPEED_MPS)).sum())
        a.add("gt_level2", (m & (levels == 2)).sum())
        moving = m & (g_speed >= STATIC_SPEED_MPS)
        a.add("gt_moving", moving.sum())
        a.add("gt_moving_accel", (moving & (g_acc > ACCEL_MOVING_MPS2)).sum())
        a.extend("moving_speed", g_speed[moving])
        a.extend("moving_accel", g_acc[moving])

    g_bounds = gt.frame_bounds(seg.timestamps_micros)
    d_bounds = det.frame_bounds(seg.timestamps_micros)
    g_matched = np.zeros(len(gt), bool)
    d_matched = np.zeros(len(det), bool)
    d_best_iou = np.zeros(len(det))
    d_pair = np.full(len(det), -1)  # matched gt row
    for f in range(frames):
        g0, g1 = g_bounds[f], g_bounds[f + 1]
        d0, d1 = d_bounds[f], d_bounds[f + 1]
        for cls in CLASSES:
            gi = g0 + np.flatnonzero(gt.types[g0:g1] == cls.value)
            di = d0 + np.flatnonzero(det.types[d0:d1] == cls.value)
            if len(gi) == 0 or len(di) == 0:
                continue
            iou = iou_3d(gt.boxes[gi], det.boxes[di])
            d_best_iou[di] = iou.max(axis=0)
            rows, cols = linear_sum_assignment(-iou)
            ok = iou[rows, cols] >= IOU_THRESHOLD[cls]
            g_matched[gi[rows[ok]]] = True
            d_matched[di[cols[ok]]] = True
            d_pair[di[cols[ok]]] = gi[rows[ok]]
    for cls in CLASSES:
        a = acc[cls]
        m = gt.types == cls.value
        for lo, hi in RANGE_BINS_M:
            b = m & (g_range >= lo) & (g_range < hi if hi < 75.0 else g_range <= hi)
            key = _bin_key(lo, hi)
            a.add(f"recall_n_{key}", b.sum())
            a.add(f"recall_hit_{key}", (b & g_matched).sum())
            for level in (1, 2):
                bl = b & (levels == level)
                a.add(f"recall_n_L{level}_{key}", bl.sum())
                a.add(f"recall_hit_L{level}_{key}", (bl & g_matched).sum())
        for level in (1, 2):
            # LEVEL_2 recall counts every box (as the evaluator at level 2 does)
            ml = m & (levels <= level)
            a.add(f"recall_n_L{level}", ml.sum())
            a.add(f"recall_hit_L{level}", (ml & g_matched).sum())
        md = det.types == cls.value
        a.add("det_boxes", md.sum())
        for cut in SCORE_CUTS:
            sel = md & (det.scores >= cut)
            a.add(f"det_n_{cut:g}", sel.sum())
            a.add(f"fp_n_{cut:g}", (sel & ~d_matched).sum())
        for lo, hi in zip(SCORE_BINS[:-1], SCORE_BINS[1:], strict=True):
            sel = md & (det.scores >= lo) & (det.scores < hi)
            key = f"{lo:.1f}"
            a.add(f"score_n_{key}", sel.sum())
            a.add(f"score_iou_{key}", d_best_iou[sel].sum())
            a.add(f"score_tp_{key}", (sel & d_matched).sum())
    _error_stats(seg, gt, det, d_pair, acc, totals)


def _pairs(gt: BoxTable, det: BoxTable, d_pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Detection rows and their source gt rows (simulator links where present)."""
    sim_ids = det.extra.get("sim_object_id")
    if sim_ids is None or gt.object_ids is None:
        d = np.flatnonzero(d_pair >= 0)
        return d, d_pair[d]
    source = det.extra.get("sim_source")
    ids = np.asarray(sim_ids).astype(str)
    usable = ids != ""
    if source is not None:
        usable &= np.asarray(source) == 0
    g_keys = np.char.add(gt.timestamps_micros.astype(str), np.char.add("|", gt.object_ids.astype(str)))
    d_keys = np.char.add(det.timestamps_micros.astype(str), np.char.add("|", ids))
    order = np.argsort(g_keys)
    pos = np.searchsorted(g_keys[order], d_keys)
    pos = np.clip(pos, 0, max(len(order) - 1, 0))
    found = usable & (len(order) > 0)
    if len(order):
        found &= g_keys[order][pos] == d_keys
    d = np.flatnonzero(found)
    return d, order[pos[d]]


def _error_stats(seg: Segment, gt: BoxTable, det: BoxTable, d_pair: np.ndarray,
                 acc: dict[ObjectType, _Acc], totals: dict[str, float]) -> None:
    d_rows, g_rows = _pairs(gt, det, d_pair)
    if len(d_rows) == 0:
        return
    gb, db = gt.boxes[g_rows], det.boxes[d_rows]
    rng_m = np.hypot(gb[:, 0], gb[:, 1])
    diff = db[:, :2] - gb[:, :2]
    ch, sh = np.cos(gb[:, 6]), np.sin(gb[:, 6])
    e_lon = diff[:, 0] * ch + diff[:, 1] * sh
    e_lat = -diff[:, 0] * sh + diff[:, 1] * ch
    err = np.hypot(e_lon, e_lat)
    h_err = np.abs(wrap_angle(db[:, 6] - gb[:, 6]))
    speed = np.linalg.norm(gt.speed[g_rows], axis=1)
    static = speed < STATIC_SPEED_MPS
    v_err = np.linalg.norm(np.nan_to_num(det.speed[d_rows]) - gt.speed[g_rows], axis=1)
    a_err = np.linalg.norm(np.nan_to_num(det.accel[d_rows]) - gt.accel[g_rows], axis=1)
    frame = np.searchsorted(seg.timestamps_micros, det.timestamps_micros[d_rows])
    ids = gt.object_ids[g_rows].astype(str) if gt.object_ids is not None else g_rows.astype(str)
    feats = det.features[d_rows] if det.features is not None and det.features.shape[1] else None
    for cls in CLASSES:
        m = gt.types[g_rows] == cls.value
        a = acc[cls]
        for lo, hi in RANGE_BINS_M:
            b = m & (rng_m >= lo) & (rng_m <= hi)
            a.extend(f"center_err_{_bin_key(lo, hi)}", err[b])
        a.extend("center_err", err[m])
        a.add("pairs", m.sum())
        a.add("flips", (m & (h_err > np.pi / 2)).sum())
        a.extend("vel_err_static", v_err[m & static])
        a.extend("vel_err_moving", v_err[m & ~static])
        a.extend("acc_err_static", a_err[m & static])
        a.extend("acc_err_moving", a_err[m & ~static])
        # lag-1 pairs: same object, consecutive frames
        idx = np.flatnonzero(m)
        if len(idx) < 2:
            continue
        o = idx[np.lexsort((frame[idx], ids[idx]))]
        nxt = (ids[o][1:] == ids[o][:-1]) & (frame[o][1:] == frame[o][:-1] + 1)
        first, second = o[:-1][nxt], o[1:][nxt]
        a.extend("lag_lon_0", e_lon[first])
        a.extend("lag_lon_1", e_lon[second])
        a.extend("lag_lat_0", e_lat[first])
        a.extend("lag_lat_1", e_lat[second])
        if feats is not None and np.isfinite(feats).all():
            same = np.sum(feats[first] * feats[second], axis=1)
            a.extend("emb_same", same / np.maximum(np.linalg.norm(feats[first], axis=1)
                                                    * np.linalg.norm(feats[second], axis=1), 1e-9))
            # different objects of the same class within a frame: pair each row with the next
            # row of the same frame in a frame-sorted order
            of = idx[np.lexsort((ids[idx], frame[idx]))]
            same_frame = (frame[of][1:] == frame[of][:-1]) & (ids[of][1:] != ids[of][:-1])
            p, q = of[:-1][same_frame], of[1:][same_frame]
            cos = np.sum(feats[p] * feats[q], axis=1) / np.maximum(
                np.linalg.norm(feats[p], axis=1) * np.linalg.norm(feats[q], axis=1), 1e-9)
            a.extend("emb_diff", cos)


def _lag1(a: _Acc) -> float:
    x = np.concatenate([a.values("lag_lon_0"), a.values("lag_lat_0")])
    y = np.concatenate([a.values("lag_lon_1"), a.values("lag_lat_1")])
    if len(x) < 3 or np.std(x) == 0 or np.std(y) == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def compute_stats(dataset_dir: str | Path, progress: bool = False) -> dict[str, Any]:
    """Computes the realism statistics of a labelled dataset folder.

    Args:
        dataset_dir: the dataset folder (DESIGN §3).
        progress: show a progress bar on stderr.

    Returns:
        ``{"dataset", "segments", "frames", "detections_per_frame", "overall", "classes":
        {name: {"gt": ..., "detector": ...}}}``; fractions are in [0, 1], a statistic without
        data is NaN. See the module docstring.

    Raises:
        InputError: if the folder is not a labelled dataset folder or a file is invalid.
    """
    from tqdm import tqdm

    folder = DatasetFolder(dataset_dir)
    names = folder.segment_names()
    if not folder.has_labels:
        raise InputError("stats need labels; the dataset folder has no labels/", path=dataset_dir)
    segments = (folder.read_segment(name) for name in tqdm(
        names, desc="stats", unit="segment", disable=not progress))
    return stats_of_segments(segments, name=str(dataset_dir))


def stats_of_segments(segments: Iterable[Segment], name: str = "") -> dict[str, Any]:
    """Like :func:`compute_stats`, on segments in memory.

    Args:
        segments: labelled segments.
        name: reported as ``dataset``.

    Returns:
        The statistics (see :func:`compute_stats`).
    """
    acc = {cls: _Acc() for cls in CLASSES}
    totals: dict[str, float] = defaultdict(float)
    overall = _Acc()
    for seg in segments:
        _segment_stats(seg, acc, totals, overall)
    frames = max(totals["frames"], 1.0)
    out: dict[str, Any] = {
        "dataset": name,
        "segments": int(totals["segments"]),
        "frames": int(totals["frames"]),
        "detections_per_frame": totals["detections"] / frames,
        "classes": {},
    }
    fp_all = sum(acc[c].count["fp_n_0.5"] for c in CLASSES)
    det_all = sum(acc[c].count["det_n_0.5"] for c in CLASSES)
    hit2 = sum(acc[c].count["recall_hit_L2"] for c in CLASSES)
    n2 = sum(acc[c].count["recall_n_L2"] for c in CLASSES)
    yaw_change = overall.values("ego_yaw_change_deg")
    out["overall"] = {"recall_level2": _ratio(hit2, n2),
                      "false_fraction_score_0.5": _ratio(fp_all, det_all),
                      "ego_yaw_change_30deg_fraction": _ratio(overall.count["segments_ego_turn"],
                                                              totals["segments"]),
                      "ego_yaw_change_deg": _quantiles(yaw_change, (0.5, 0.9))}
    for cls in CLASSES:
        a = acc[cls]
        c = a.count
        if c["gt_boxes"] == 0 and c["det_boxes"] == 0:
            continue
        recall_range = {}
        for lo, hi in RANGE_BINS_M:
            key = _bin_key(lo, hi)
            recall_range[key] = {
                "all": _ratio(c[f"recall_hit_{key}"], c[f"recall_n_{key}"]),
                "level1": _ratio(c[f"recall_hit_L1_{key}"], c[f"recall_n_L1_{key}"]),
                "level2_only": _ratio(c[f"recall_hit_L2_{key}"], c[f"recall_n_L2_{key}"]),
                "num_gt": int(c[f"recall_n_{key}"]),
            }
        score_table = []
        for lo, hi in zip(SCORE_BINS[:-1], SCORE_BINS[1:], strict=True):
            key = f"{lo:.1f}"
            n = c[f"score_n_{key}"]
            score_table.append({"score_lo": lo, "score_hi": min(hi, 1.0), "count": int(n),
                                "mean_iou": _ratio(c[f"score_iou_{key}"], n),
                                "true_fraction": _ratio(c[f"score_tp_{key}"], n)})
        same, diff = a.values("emb_same"), a.values("emb_diff")
        out["classes"][cls.key] = {
            "gt": {
                "boxes_per_frame": c["gt_boxes"] / frames,
                "static_fraction": _ratio(c["gt_static"], c["gt_boxes"]),
                "level2_fraction": _ratio(c["gt_level2"], c["gt_boxes"]),
                "moving_speed_mps": _quantiles(a.values("moving_speed")),
                "moving_accel_mps2": _quantiles(a.values("moving_accel")),
                "moving_accel_above_0.5_fraction": _ratio(c["gt_moving_accel"], c["gt_moving"]),
                "fd_speed_error_median_mps": float(np.median(a.values("fd_speed_err")))
                if len(a.values("fd_speed_err")) else float("nan"),
                "fd_accel_error_median_mps2": float(np.median(a.values("fd_accel_err")))
                if len(a.values("fd_accel_err")) else float("nan"),
                # issue 11: the shape of the motion, and the labels against the truth
                "heading_off_axis_10deg_fraction": _ratio(c["gt_off_axis"], c["gt_boxes"]),
                "moving_above_1_heading_off_axis_10deg_fraction": _ratio(c["gt_moving1_off_axis"],
                                                                         c["gt_moving1"]),
                "moving_above_1_turning_0.15_fraction": _ratio(c["gt_moving1_turning"],
                                                               c["gt_moving1_rate"]),
                "moving_above_1_lateral_accel_1_fraction": _ratio(c["gt_moving1_lateral"],
                                                                  c["gt_moving1"]),
                "moving_above_0.2_accel_above_0.3_fraction": _ratio(c["gt_moving02_accel"],
                                                                    c["gt_moving02"]),
                "label_speed_error_mps": {part: _ratio(c[f"label_v_{part}"], c[f"label_n_{part}"])
                                          for part in ("all", "static", "moving")},
                "label_accel_error_mps2": {part: _ratio(c[f"label_a_{part}"], c[f"label_n_{part}"])
                                           for part in ("all", "static", "moving")},
                "fd_1s_speed_error_median_mps": float(np.median(a.values("fd1s_speed_err")))
                if len(a.values("fd1s_speed_err")) else float("nan"),
            },
            "detector": {
                "detections_per_frame": c["det_boxes"] / frames,
                "recall_level1": _ratio(c["recall_hit_L1"], c["recall_n_L1"]),
                "recall_level2": _ratio(c["recall_hit_L2"], c["recall_n_L2"]),
                "recall_by_range": recall_range,
                "fp_per_frame": {f"score>={cut:g}": c[f"fp_n_{cut:g}"] / frames for cut in SCORE_CUTS},
                "false_fraction_score_0.5": _ratio(c["fp_n_0.5"], c["det_n_0.5"]),
                "center_error_m": {
                    "mean": _mean(a.values("center_err")),
                    **{_bin_key(lo, hi): _mean(a.values(f"center_err_{_bin_key(lo, hi)}"))
                       for lo, hi in RANGE_BINS_M},
                },
                "center_error_lag1_autocorr": _lag1(a),
                "heading_flip_rate": _ratio(c["flips"], c["pairs"]),
                "velocity_error_mps": {"static": _mean(a.values("vel_err_static")),
                                       "moving": _mean(a.values("vel_err_moving"))},
                "accel_error_mps2": {"static": _mean(a.values("acc_err_static")),
                                     "moving": _mean(a.values("acc_err_moving"))},
                "embedding_cosine": {"same_object": _mean(same), "different_objects": _mean(diff)},
                "score_vs_iou": score_table,
            },
        }
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if np.isnan(v) else f"{v:.3f}"
    return str(v)


def format_stats(stats: dict[str, Any]) -> str:
    """Renders :func:`compute_stats` output as plain-text tables."""
    lines = [f"dataset {stats['dataset']}: {stats['segments']} segments, {stats['frames']} frames, "
             f"{stats['detections_per_frame']:.1f} detections/frame",
             f"overall LEVEL_2 recall {_fmt(stats['overall']['recall_level2'])}, "
             f"false share of score>=0.5 detections "
             f"{_fmt(stats['overall']['false_fraction_score_0.5'])}",
             f"ego yaw change >= 30 deg in a share {_fmt(stats['overall']['ego_yaw_change_30deg_fraction'])}"
             f" of segments (change p50 {_fmt(stats['overall']['ego_yaw_change_deg']['p50'])}, "
             f"p90 {_fmt(stats['overall']['ego_yaw_change_deg']['p90'])} deg)", ""]
    classes = stats["classes"]
    names = list(classes)

    def table(title: str, rows: list[tuple[str, list[Any]]]) -> None:
        lines.append(title)
        width = max(len(r[0]) for r in rows) + 2
        lines.append(" " * width + "".join(f"{n:>12}" for n in names))
        for label, vals in rows:
            lines.append(f"{label:<{width}}" + "".join(f"{_fmt(v):>12}" for v in vals))
        lines.append("")

    def col(*path: str) -> list[Any]:
        out = []
        for n in names:
            v: Any = classes[n]
            for p in path:
                v = v.get(p, float("nan")) if isinstance(v, dict) else float("nan")
            out.append(v)
        return out

    table("ground truth (boxes with lidar points)", [
        ("boxes / frame", col("gt", "boxes_per_frame")),
        ("static fraction (<0.2 m/s)", col("gt", "static_fraction")),
        ("LEVEL_2 fraction", col("gt", "level2_fraction")),
        ("moving speed p50", col("gt", "moving_speed_mps", "p50")),
        ("moving speed p90", col("gt", "moving_speed_mps", "p90")),
        ("moving |a| p50", col("gt", "moving_accel_mps2", "p50")),
        ("moving |a| p90", col("gt", "moving_accel_mps2", "p90")),
        ("moving |a|>0.5 fraction", col("gt", "moving_accel_above_0.5_fraction")),
        ("fd speed err median", col("gt", "fd_speed_error_median_mps")),
        ("fd accel err median", col("gt", "fd_accel_error_median_mps2")),
        ("heading >=10 deg off ego axes", col("gt", "heading_off_axis_10deg_fraction")),
        ("  of moving (>1 m/s)", col("gt", "moving_above_1_heading_off_axis_10deg_fraction")),
        ("moving (>1) turning >=0.15 rad/s", col("gt", "moving_above_1_turning_0.15_fraction")),
        ("moving (>1) lateral |a| >=1", col("gt", "moving_above_1_lateral_accel_1_fraction")),
        ("moving (>0.2) |a|>0.3 fraction", col("gt", "moving_above_0.2_accel_above_0.3_fraction")),
        ("label speed err vs truth", col("gt", "label_speed_error_mps", "all")),
        ("  static / moving", [f"{_fmt(s)}/{_fmt(m)}" for s, m in zip(
            col("gt", "label_speed_error_mps", "static"), col("gt", "label_speed_error_mps", "moving"),
            strict=True)]),
        ("label accel err vs truth", col("gt", "label_accel_error_mps2", "all")),
        ("  static / moving", [f"{_fmt(s)}/{_fmt(m)}" for s, m in zip(
            col("gt", "label_accel_error_mps2", "static"), col("gt", "label_accel_error_mps2", "moving"),
            strict=True)]),
        ("1 s fd speed err median", col("gt", "fd_1s_speed_error_median_mps")),
    ])
    rows = [("detections / frame", col("detector", "detections_per_frame")),
            ("recall LEVEL_1", col("detector", "recall_level1")),
            ("recall LEVEL_2", col("detector", "recall_level2"))]
    for lo, hi in RANGE_BINS_M:
        key = _bin_key(lo, hi)
        rows.append((f"recall {key}", col("detector", "recall_by_range", key, "all")))
        rows.append((f"recall L1 {key}", col("detector", "recall_by_range", key, "level1")))
    for cut in SCORE_CUTS:
        rows.append((f"FP / frame score>={cut:g}", col("detector", "fp_per_frame", f"score>={cut:g}")))
    rows += [("false share score>=0.5", col("detector", "false_fraction_score_0.5")),
             ("centre err mean (m)", col("detector", "center_error_m", "mean"))]
    for lo, hi in RANGE_BINS_M:
        rows.append((f"centre err {_bin_key(lo, hi)}", col("detector", "center_error_m",
                                                           _bin_key(lo, hi))))
    rows += [("centre err lag-1 autocorr", col("detector", "center_error_lag1_autocorr")),
             ("heading flip rate", col("detector", "heading_flip_rate")),
             ("velocity err static", col("detector", "velocity_error_mps", "static")),
             ("velocity err moving", col("detector", "velocity_error_mps", "moving")),
             ("accel err static", col("detector", "accel_error_mps2", "static")),
             ("accel err moving", col("detector", "accel_error_mps2", "moving")),
             ("embedding cos same obj", col("detector", "embedding_cosine", "same_object")),
             ("embedding cos diff obj", col("detector", "embedding_cosine", "different_objects"))]
    table("detector", rows)
    for n in names:
        lines.append(f"score vs IoU ({n}): score bin, count, mean best IoU, true fraction")
        for r in classes[n]["detector"]["score_vs_iou"]:
            lines.append(f"  [{r['score_lo']:.1f}, {r['score_hi']:.1f})  {r['count']:>8}  "
                         f"{_fmt(r['mean_iou']):>7}  {_fmt(r['true_fraction']):>7}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
