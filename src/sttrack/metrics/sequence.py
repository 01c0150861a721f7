"""One segment and class prepared for matching: frame offsets, id codes and the pair graph.

:class:`ClassSequence` is what every metric kernel reads. It is built either from the labels and
tracks tables of one segment (:func:`build_sequences`, 3D IoU, DESIGN §5) or from per-frame
similarity matrices (:meth:`ClassSequence.from_similarity`, for 2D benchmarks and parity tests).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from sttrack.data.io import BoxTable
from sttrack.geometry.iou import bev_corners
from sttrack.metrics.config import EvalConfig
from sttrack.metrics.matching import FIXED_POINT, frame_edges
from sttrack.types import TRACKED_TYPES, Difficulty, ObjectType


@dataclasses.dataclass(frozen=True, eq=False)
class ClassSequence:
    """Ground truth and predictions of one class in one segment, with their pair graph.

    Rows are grouped by frame (``*_off`` are (F + 1,) offsets), in file order within a frame.
    Ids are those of this one class (Waymo evaluates each class as its own breakdown). A gt id
    occurs at most once per frame; a pred id may repeat (a malformed tracker): at each score
    cutoff the first of its rows passing the cutoff is used and the later ones are ignored
    (:func:`~sttrack.metrics.matching.sweep`, :func:`used_at_cutoff`). Edges are the (gt, pred)
    pairs of a frame with similarity > 0, sorted by gt row.

    Attributes:
        gt_off: (F + 1,) int64.
        gt_code: (G,) int64 gt id codes in ``[0, n_gt_codes)``.
        gt_counts: (G,) bool: at or below the evaluated level.
        gt_speed_bin: (G,) int64 MOTP_S speed bin (0 static, 1 slow, 2 fast).
        gt_range_bin: (G,) int64 range bin.
        n_gt_codes: number of gt ids.
        pr_off: (F + 1,) int64.
        pr_code: (P,) int64 pred id codes.
        pr_score: (P,) float64.
        pr_range_bin: (P,) int64.
        n_pr_codes: number of pred ids.
        edge_off: (F + 1,) int64.
        edge_gt: (E,) int64 gt rows.
        edge_pr: (E,) int64 pred rows.
        edge_iou: (E,) float64 similarity (3D IoU).
        edge_ok: (E,) bool: can match for MOTA (IoU ≥ threshold).
        edge_state_ok: (E,) bool: can match for S-MOTA (also the velocity/acceleration test).
        edge_err: (E, 3) int64 position, velocity, acceleration errors in fixed point.
        edge_large: (E, 3) bool: each error above its MOTP_S α.
    """

    gt_off: np.ndarray
    gt_code: np.ndarray
    gt_counts: np.ndarray
    gt_speed_bin: np.ndarray
    gt_range_bin: np.ndarray
    n_gt_codes: int
    pr_off: np.ndarray
    pr_code: np.ndarray
    pr_score: np.ndarray
    pr_range_bin: np.ndarray
    n_pr_codes: int
    edge_off: np.ndarray
    edge_gt: np.ndarray
    edge_pr: np.ndarray
    edge_iou: np.ndarray
    edge_ok: np.ndarray
    edge_state_ok: np.ndarray
    edge_err: np.ndarray
    edge_large: np.ndarray

    @property
    def num_frames(self) -> int:
        """Number of frames F."""
        return len(self.gt_off) - 1

    def subset(self, gt_keep: np.ndarray, pr_keep: np.ndarray) -> ClassSequence:
        """The sequence restricted to some gt and pred rows (and the edges between them).

        Args:
            gt_keep: (G,) bool.
            pr_keep: (P,) bool.

        Returns:
            A compact sequence with the same frames and id codes.
        """
        def offsets(off: np.ndarray, keep: np.ndarray) -> np.ndarray:
            return np.concatenate([[0], np.cumsum(keep)])[off].astype(np.int64)

        def new_index(keep: np.ndarray) -> np.ndarray:
            return (np.cumsum(keep) - 1).astype(np.int64)

        edge_keep = gt_keep[self.edge_gt] & pr_keep[self.edge_pr]
        return ClassSequence(
            gt_off=offsets(self.gt_off, gt_keep), gt_code=self.gt_code[gt_keep],
            gt_counts=self.gt_counts[gt_keep], gt_speed_bin=self.gt_speed_bin[gt_keep],
            gt_range_bin=self.gt_range_bin[gt_keep], n_gt_codes=self.n_gt_codes,
            pr_off=offsets(self.pr_off, pr_keep), pr_code=self.pr_code[pr_keep],
            pr_score=self.pr_score[pr_keep], pr_range_bin=self.pr_range_bin[pr_keep],
            n_pr_codes=self.n_pr_codes, edge_off=offsets(self.edge_off, edge_keep),
            edge_gt=new_index(gt_keep)[self.edge_gt[edge_keep]],
            edge_pr=new_index(pr_keep)[self.edge_pr[edge_keep]],
            edge_iou=self.edge_iou[edge_keep], edge_ok=self.edge_ok[edge_keep],
            edge_state_ok=self.edge_state_ok[edge_keep], edge_err=self.edge_err[edge_keep],
            edge_large=self.edge_large[edge_keep],
        )

    @classmethod
    def from_similarity(
        cls,
        frames: Sequence[tuple[Sequence[object], Sequence[object], np.ndarray]],
        threshold: float,
        scores: Sequence[np.ndarray] | None = None,
    ) -> ClassSequence:
        """Builds a sequence from per-frame similarity matrices (e.g. 2D IoU of a MOT benchmark).

        Args:
            frames: per frame ``(gt_ids (N,), pred_ids (M,), similarity (N, M))``; a pair can
                match iff similarity ≥ ``threshold``.
            threshold: the can-match threshold.
            scores: per frame (M,) pred scores (default 1).

        Returns:
            The sequence; every gt counts (no levels), no states (S-MOTA equals MOTA).
        """
        gt_names: dict[object, int] = {}
        pr_names: dict[object, int] = {}
        gt_code: list[int] = []
        pr_code: list[int] = []
        pr_score: list[float] = []
        eg: list[np.ndarray] = []
        ep: list[np.ndarray] = []
        ew: list[np.ndarray] = []
        gt_off = [0]
        pr_off = [0]
        edge_off = [0]
        for f, (gids, pids, sim) in enumerate(frames):
            sim = np.asarray(sim, np.float64).reshape(len(gids), len(pids))
            g0 = len(gt_code)
            p0 = len(pr_code)
            gt_code += [gt_names.setdefault(g, len(gt_names)) for g in gids]
            pr_code += [pr_names.setdefault(p, len(pr_names)) for p in pids]
            pr_score += list(np.ones(len(pids)) if scores is None
                             else np.asarray(scores[f], np.float32).astype(np.float64))
            ii, jj = np.nonzero(sim > 0)
            eg.append(ii + g0)
            ep.append(jj + p0)
            ew.append(sim[ii, jj])
            gt_off.append(len(gt_code))
            pr_off.append(len(pr_code))
            edge_off.append(edge_off[-1] + len(ii))
        ng, npr = len(gt_code), len(pr_code)
        iou = np.concatenate(ew) if ew else np.zeros(0)
        ne = len(iou)
        ok = iou >= threshold
        return cls(
            gt_off=np.asarray(gt_off, np.int64), gt_code=np.asarray(gt_code, np.int64),
            gt_counts=np.ones(ng, bool), gt_speed_bin=np.zeros(ng, np.int64),
            gt_range_bin=np.zeros(ng, np.int64), n_gt_codes=len(gt_names),
            pr_off=np.asarray(pr_off, np.int64), pr_code=np.asarray(pr_code, np.int64),
            pr_score=np.asarray(pr_score, np.float64), pr_range_bin=np.zeros(npr, np.int64),
            n_pr_codes=len(pr_names), edge_off=np.asarray(edge_off, np.int64),
            edge_gt=np.concatenate(eg).astype(np.int64) if eg else np.zeros(0, np.int64),
            edge_pr=np.concatenate(ep).astype(np.int64) if ep else np.zeros(0, np.int64),
            edge_iou=iou, edge_ok=ok, edge_state_ok=ok.copy(),
            edge_err=np.zeros((ne, 3), np.int64), edge_large=np.zeros((ne, 3), bool),
        )


def gt_levels(table: BoxTable) -> np.ndarray:
    """Difficulty level of each gt: its ``difficulty`` if set, else LEVEL_2 iff ≤ 5 points."""
    assert table.difficulty is not None and table.num_lidar_points is not None
    implied = np.where(table.num_lidar_points <= 5, Difficulty.LEVEL_2, Difficulty.LEVEL_1)
    return np.where(table.difficulty > 0, table.difficulty, implied).astype(np.int64)


def id_codes(object_ids: np.ndarray) -> np.ndarray:
    """(R,) int64 codes of string ids: equal ids get equal codes (order of first appearance)."""
    # Dicts, not pyarrow's dictionary_encode: pa.array() of Python objects imports pandas.
    ids = object_ids.tolist() if isinstance(object_ids, np.ndarray) else list(object_ids)
    code = {i: k for k, i in enumerate(dict.fromkeys(ids))}  # in order of first appearance
    return np.array([code[i] for i in ids], np.int64).reshape(len(ids))


def first_per_frame(timestamps_micros: np.ndarray, codes: np.ndarray,
                    types: np.ndarray | None = None) -> np.ndarray:
    """(R,) bool: the first row of each (timestamp, type, id code); False for later duplicates.

    Args:
        timestamps_micros: (R,) frame of each row.
        codes: (R,) int64 id codes (:func:`id_codes`).
        types: (R,) object types; ``None``: one class (ids are compared within a class, so
            the same id on two types is two objects).
    """
    if len(timestamps_micros) == 0:
        return np.zeros(0, bool)
    ts = timestamps_micros.astype(np.int64)
    frame_index = np.concatenate([[0], np.cumsum(ts[1:] != ts[:-1])]) if np.all(
        ts[1:] >= ts[:-1]) else np.unique(ts, return_inverse=True)[1].reshape(-1)
    key = frame_index.astype(np.int64) * (int(codes.max()) + 1) + codes
    if types is not None:
        type_code = np.unique(types, return_inverse=True)[1].reshape(-1).astype(np.int64)
        key = key * (int(type_code.max()) + 1) + type_code
    _, first = np.unique(key, return_index=True)  # stable sort: the first occurrence
    keep = np.zeros(len(timestamps_micros), bool)
    keep[first] = True
    return keep


def used_at_cutoff(pr_off: np.ndarray, pr_code: np.ndarray, pr_score: np.ndarray,
                   cutoff: float) -> np.ndarray:
    """(P,) bool: the preds used at one score cutoff (Waymo's duplicate rule, DESIGN §5).

    A pred is used iff its score is ≥ ``cutoff`` and no earlier row of its frame with the same
    id also is: duplicates are resolved after the score filter.

    Args:
        pr_off: (F + 1,) frame offsets of the preds.
        pr_code: (P,) pred id codes.
        pr_score: (P,) scores (float32 values).
        cutoff: the cutoff, compared in float32 like the scores.
    """
    passing = pr_score >= float(np.float32(cutoff))
    used = np.zeros(len(pr_code), bool)
    rows = np.flatnonzero(passing)
    if len(rows) == 0:
        return used
    frame_of = np.repeat(np.arange(len(pr_off) - 1, dtype=np.int64), np.diff(pr_off))
    key = frame_of[rows] * (int(pr_code.max()) + 1) + pr_code[rows]
    _, first = np.unique(key, return_index=True)
    used[rows[first]] = True
    return used


def duplicate_count(table: BoxTable, codes: np.ndarray | None = None) -> int:
    """Rows of a tracks table that repeat an earlier row's id within one class and frame.

    Args:
        table: the tracks.
        codes: (R,) :func:`id_codes` of its ids, if the caller has them already.
    """
    if table.object_ids is None or len(table) == 0:
        return 0
    codes = id_codes(table.object_ids) if codes is None else codes
    return int((~first_per_frame(table.timestamps_micros, codes, table.types)).sum())


def _compact(codes: np.ndarray) -> tuple[np.ndarray, int]:
    """Renumbers codes to 0..n-1."""
    uniq, inverse = np.unique(codes, return_inverse=True)
    return inverse.astype(np.int64).reshape(-1), len(uniq)


def _nan_to_zero(a: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(a), 0.0, a)


def _bins(values: np.ndarray, lower_edges: Sequence[float]) -> np.ndarray:
    return np.searchsorted(np.asarray(lower_edges, np.float64), values, side="right").astype(
        np.int64) - 1


def build_sequences(labels: BoxTable, tracks: BoxTable, frames_micros: np.ndarray, *, level: int,
                    config: EvalConfig, track_codes: np.ndarray | None = None
                    ) -> dict[ObjectType, ClassSequence]:
    """Prepares one segment for every evaluated class.

    Args:
        labels: the segment's ground truth (rows at timestamps in ``frames_micros``).
        tracks: the segment's tracks (same).
        frames_micros: (F,) sorted frame timestamps.
        level: evaluated difficulty level (1 or 2).
        config: thresholds.
        track_codes: (P,) :func:`id_codes` of the tracks' ids, if the caller has them already.

    Returns:
        A :class:`ClassSequence` per class of :data:`~sttrack.types.TRACKED_TYPES`.
    """
    assert labels.num_lidar_points is not None and labels.object_ids is not None
    assert tracks.object_ids is not None and tracks.scores is not None
    gt_keep = labels.num_lidar_points > 0
    gt_codes = id_codes(labels.object_ids)
    pr_codes = id_codes(tracks.object_ids) if track_codes is None else track_codes
    out = {}
    for object_type in TRACKED_TYPES:
        # Every row of the class: duplicate pred ids are resolved per cutoff by the kernels.
        g = gt_keep & (labels.types == object_type)
        p = tracks.types == object_type
        out[object_type] = _build(labels.take(g), gt_codes[g], tracks.take(p), pr_codes[p],
                                  frames_micros, level, config, object_type)
    return out


def _build(gt: BoxTable, gt_ids: np.ndarray, pr: BoxTable, pr_ids: np.ndarray,
           frames: np.ndarray, level: int, config: EvalConfig,
           object_type: ObjectType) -> ClassSequence:
    assert gt.object_ids is not None and pr.object_ids is not None and pr.scores is not None
    gt_off = gt.frame_bounds(frames) if len(frames) else np.zeros(1, np.int64)
    pr_off = pr.frame_bounds(frames) if len(frames) else np.zeros(1, np.int64)
    gt_off = np.asarray(gt_off, np.int64)
    pr_off = np.asarray(pr_off, np.int64)
    gt_code, n_gt_codes = _compact(gt_ids)
    pr_code, n_pr_codes = _compact(pr_ids)
    edge_off, eg, ep, iou = frame_edges(gt_off, gt.boxes, bev_corners(gt.boxes), pr_off,
                                        pr.boxes, bev_corners(pr.boxes))
    gt_v = _nan_to_zero(gt.speed)
    gt_a = _nan_to_zero(gt.accel)
    pr_v = _nan_to_zero(pr.speed)
    pr_a = _nan_to_zero(pr.accel)
    pos_err = np.hypot(*(pr.boxes[ep, :2] - gt.boxes[eg, :2]).T)
    vel_err = np.hypot(*(pr_v[ep] - gt_v[eg]).T)
    acc_err = np.hypot(*(pr_a[ep] - gt_a[eg]).T)
    err = np.stack([pos_err, vel_err, acc_err], axis=1).reshape(-1, 3)
    key = object_type.key
    alpha = np.array([config.large_error_position_m[key], config.large_error_velocity_mps[key],
                      config.large_error_accel_mps2[key]])
    ok = iou >= config.iou_threshold[key]
    state_ok = ok & (vel_err < config.velocity_threshold_mps[key]) & (
        acc_err < config.accel_threshold_mps2[key])
    gt_speed = np.hypot(gt_v[:, 0], gt_v[:, 1])
    speed_bin = np.where(gt_speed < config.static_speed_mps[key], 0,
                         np.where(gt_speed < config.fast_speed_mps[key], 1, 2)).astype(np.int64)
    return ClassSequence(
        gt_off=gt_off, gt_code=gt_code,
        gt_counts=gt_levels(gt) <= level if len(gt) else np.zeros(0, bool),
        gt_speed_bin=speed_bin,
        gt_range_bin=_bins(np.hypot(gt.boxes[:, 0], gt.boxes[:, 1]), config.range_bins_m),
        n_gt_codes=n_gt_codes,
        pr_off=pr_off, pr_code=pr_code,
        pr_score=pr.scores.astype(np.float64),
        pr_range_bin=_bins(np.hypot(pr.boxes[:, 0], pr.boxes[:, 1]), config.range_bins_m),
        n_pr_codes=n_pr_codes,
        edge_off=edge_off, edge_gt=eg, edge_pr=ep, edge_iou=iou, edge_ok=ok,
        edge_state_ok=state_ok, edge_err=np.round(err * FIXED_POINT).astype(np.int64),
        edge_large=err > alpha,
    )
