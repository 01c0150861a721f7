"""Per-box evaluation events of one segment: matches, id switches, false positives, misses.

The evaluator (:mod:`sttrack.metrics`) sweeps all 101 score cutoffs in compiled code and keeps only
counts. A viewer needs the same decisions box by box at one cutoff (MOTA's best, DESIGN §5), so
this module replays the Waymo matching of DESIGN §5 frame by frame on the
:class:`~sttrack.metrics.sequence.ClassSequence` that the evaluator itself builds (same IoU, same
can-match flags, same difficulty levels) and with its solver
(:func:`~sttrack.metrics.matching.sparse_max_matching`):

1. pairs of the memory whose ids are both present and can match are kept;
2. the other can-match pairs are matched by maximum-weight (sum of IoU) assignment;
3. a matched gt whose memory holds another pred is a mismatch (an id switch), +1 when the pred was
   in memory with another gt absent from the frame (GT eviction);
4. the memory stores the new pairs (forgetting the pairs they replace) and keeps unmatched gts'.

The preds of a class are those with score ≥ the cutoff, the first row of each id per frame kept
(duplicates are resolved after the cutoff, as Waymo does). The replay's totals are tested to equal
the evaluator's counts at that cutoff, so the two cannot drift apart silently.

The per-frame loop is Python over the matched pairs (one cutoff, once per viewed segment): 1-2 s
per tracker for 200 frames of ~100 objects on the shared 2-core machine, part of the seconds a
replay takes to write and run once, so it is not compiled.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sttrack.data.io import BoxTable
from sttrack.metrics.clear import float32_cutoffs
from sttrack.metrics.config import EvalConfig
from sttrack.metrics.matching import matching_workspace, sparse_max_matching
from sttrack.metrics.sequence import ClassSequence, build_sequences, first_per_frame, id_codes
from sttrack.types import TRACKED_TYPES, ObjectType

# Status of a gt row.
GT_IGNORED, GT_MATCHED, GT_MISS = 0, 1, 2
"""Not evaluated (no lidar point, other class, or unmatched above the level), matched, missed."""
# Status of a track row.
PR_UNUSED, PR_MATCHED, PR_FP = 0, 1, 2
"""Not evaluated (score below the cutoff, duplicate id, or untracked class), matched, false positive."""


@dataclasses.dataclass(frozen=True, eq=False)
class SegmentEvents:
    """Evaluation decisions of one tracks table against its labels, row by row.

    Attributes:
        gt_status: (G,) uint8 ``GT_*`` per labels row.
        track_status: (P,) uint8 ``PR_*`` per tracks row.
        track_gt: (P,) int64 labels row matched to each tracks row, -1 where none.
        mismatches: (P,) uint8 mismatches counted at each matched tracks row (0, 1 or 2): the id
            switches of DESIGN §5.
        cutoffs: per class key (``"vehicle"``...), the score cutoff used.
    """

    gt_status: np.ndarray
    track_status: np.ndarray
    track_gt: np.ndarray
    mismatches: np.ndarray
    cutoffs: dict[str, float]

    def counts(self) -> dict[str, int]:
        """Totals: ``matches``, ``fp``, ``miss``, ``mismatch``."""
        return {"matches": int((self.track_status == PR_MATCHED).sum()),
                "fp": int((self.track_status == PR_FP).sum()),
                "miss": int((self.gt_status == GT_MISS).sum()),
                "mismatch": int(self.mismatches.sum())}


def segment_events(labels: BoxTable, tracks: BoxTable, frames_micros: np.ndarray,
                   cutoffs: dict[str, float], *, level: int = 2,
                   config: EvalConfig | None = None) -> SegmentEvents:
    """Replays the evaluation of one segment at one score cutoff per class.

    Args:
        labels: the segment's ground truth (G rows).
        tracks: the segment's tracks (P rows), at the same frames.
        frames_micros: (F,) sorted frame timestamps of the segment.
        cutoffs: per class key, the score cutoff (e.g. ``EvalResult.best_cutoffs()``).
        level: difficulty level, 1 or 2.
        config: thresholds (default :class:`EvalConfig`).

    Returns:
        The decisions per row.
    """
    config = config or EvalConfig()
    assert labels.num_lidar_points is not None and tracks.scores is not None
    assert tracks.object_ids is not None
    frames_micros = np.asarray(frames_micros, np.int64)
    gt_status = np.zeros(len(labels), np.uint8)
    track_status = np.zeros(len(tracks), np.uint8)
    track_gt = np.full(len(tracks), -1, np.int64)
    mismatches = np.zeros(len(tracks), np.uint8)
    pr_codes = id_codes(tracks.object_ids)
    for object_type in TRACKED_TYPES:
        key = object_type.key
        cut = float(float32_cutoffs(np.array([cutoffs.get(key, 0.0)]))[0])
        g_rows = np.flatnonzero((labels.types == object_type) & (labels.num_lidar_points > 0))
        p_mask = (tracks.types == object_type) & (tracks.scores.astype(np.float64) >= cut)
        p_rows = np.flatnonzero(p_mask)
        p_rows = p_rows[first_per_frame(tracks.timestamps_micros[p_rows], pr_codes[p_rows])]
        seq = build_sequences(labels.take(g_rows), tracks.take(p_rows), frames_micros,
                              level=level, config=config)[ObjectType(object_type)]
        if len(seq.gt_code) != len(g_rows) or len(seq.pr_code) != len(p_rows):
            raise RuntimeError("build_sequences dropped rows the viewer passed it; its row "
                               "selection changed and segment_events must follow it")
        g_stat, p_gt, p_mis = _replay(seq)
        gt_status[g_rows] = g_stat
        track_status[p_rows] = np.where(p_gt >= 0, PR_MATCHED, PR_FP)
        track_gt[p_rows] = np.where(p_gt >= 0, g_rows[np.maximum(p_gt, 0)], -1)
        mismatches[p_rows] = p_mis
    return SegmentEvents(gt_status, track_status, track_gt, mismatches,
                         {t.key: float(cutoffs.get(t.key, 0.0)) for t in TRACKED_TYPES})


def _remember(gt_mem: np.ndarray, pr_mem: np.ndarray, gc: int, pc: int) -> None:
    """Stores the pair (gc, pc); forgets the pairs it replaces (as the evaluator's kernel)."""
    og = pr_mem[pc]
    if og >= 0 and og != gc:
        gt_mem[og] = -1
    old = gt_mem[gc]
    if old >= 0 and old != pc and pr_mem[old] == gc:
        pr_mem[old] = -1
    gt_mem[gc] = pc
    pr_mem[pc] = gc


def _replay(seq: ClassSequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The matching of every frame of a sequence in which every pred takes part.

    Returns:
        (G,) uint8 gt status, (P,) int64 matched gt row per pred (-1: false positive) and (P,)
        uint8 mismatches per pred.
    """
    n_pr = len(seq.pr_code)
    gt_status = np.where(seq.gt_counts, GT_MISS, GT_IGNORED).astype(np.uint8)
    pr_gt = np.full(n_pr, -1, np.int64)
    pr_mis = np.zeros(n_pr, np.uint8)
    gt_mem = np.full(seq.n_gt_codes, -1, np.int64)
    pr_mem = np.full(seq.n_pr_codes, -1, np.int64)
    gt_present = np.zeros(seq.n_gt_codes, bool)
    for f in range(seq.num_frames):
        g0, g1 = int(seq.gt_off[f]), int(seq.gt_off[f + 1])
        p0, p1 = int(seq.pr_off[f]), int(seq.pr_off[f + 1])
        e0, e1 = int(seq.edge_off[f]), int(seq.edge_off[f + 1])
        ng, npr = g1 - g0, p1 - p0
        ok = np.flatnonzero(seq.edge_ok[e0:e1]) + e0
        eg = seq.edge_gt[ok] - g0
        ep = seq.edge_pr[ok] - p0
        gt_present[seq.gt_code[g0:g1]] = True
        m_col = np.full(ng, -1, np.int64)
        m_row = np.full(npr, -1, np.int64)
        # 1. Pairs of the memory that are present and can match.
        if len(ok):
            mem_pr = gt_mem[seq.gt_code[g0 + eg]]
            keep = (mem_pr >= 0) & (mem_pr == seq.pr_code[p0 + ep])
            m_col[eg[keep]] = ep[keep]
            m_row[ep[keep]] = eg[keep]
        # 2. Maximum-weight assignment of the other can-match pairs (the evaluator's solver).
        rem = (m_col[eg] < 0) & (m_row[ep] < 0) if len(ok) else np.zeros(0, bool)
        if rem.any():
            er, ec = eg[rem].astype(np.int64), ep[rem].astype(np.int64)
            ew = seq.edge_iou[ok[rem]].astype(np.float64)
            match_edge = np.full(ng, -1, np.int64)
            sparse_max_matching(ng, npr, er, ec, ew, len(er), m_col, m_row, match_edge,
                                matching_workspace(ng, npr))
        # 3. Counts against the memory before this frame.
        matched = np.flatnonzero(m_col >= 0)
        for i in matched:
            gc = int(seq.gt_code[g0 + i])
            pc = int(seq.pr_code[p0 + m_col[i]])
            n_mis = 0
            if gt_mem[gc] >= 0 and gt_mem[gc] != pc:
                n_mis += 1
            og = pr_mem[pc]
            if og >= 0 and og != gc and not gt_present[og]:
                n_mis += 1
            pr_mis[p0 + m_col[i]] = n_mis
            pr_gt[p0 + m_col[i]] = g0 + i
            gt_status[g0 + i] = GT_MATCHED
        # 4. Memory: pairs that are alone in their component first, then the others (the
        # kernel's order), each in gt row order.
        deg_g = np.bincount(eg, minlength=ng)
        deg_p = np.bincount(ep, minlength=npr)
        alone = np.zeros(ng, bool)
        if len(ok):
            single = (deg_g[eg] == 1) & (deg_p[ep] == 1)
            alone[eg[single]] = True
        for i in list(matched[alone[matched]]) + list(matched[~alone[matched]]):
            _remember(gt_mem, pr_mem, int(seq.gt_code[g0 + i]), int(seq.pr_code[p0 + m_col[i]]))
        gt_present[seq.gt_code[g0:g1]] = False
    return gt_status, pr_gt, pr_mis
