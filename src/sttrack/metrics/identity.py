"""Identity metrics at one score cutoff: IDF1 (Ristani et al. 2016) and HOTA (Luiten et al. 2021).

Both follow TrackEval's definitions, with 3D IoU as the similarity:

- IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN). IDTP is the maximum, over one-to-one assignments of gt
  ids to pred ids, of the number of frames in which the assigned pair has IoU ≥ the class's IoU
  threshold (one segment at a time: ids are per segment).
- HOTA_α = sqrt(DetA_α · AssA_α), averaged over α = 0.05..0.95. Per frame, gts and preds are
  matched by the Hungarian algorithm maximising ``global_alignment(g, p) · IoU`` where
  ``global_alignment = Σ_t s_iou / (|g| + |p| − Σ_t s_iou)``, ``s_iou = IoU / (row sum + column
  sum − IoU)``; a matched pair is a TP at α iff IoU ≥ α. DetA_α = TP / (TP + FN + FP), AssA_α =
  Σ_TP A(c) / TP with A(c) = TPA / (TPA + FNA + FPA) of the pair of each TP.

Counts are int64 sums over segments (AssA's numerator in fixed point), so shards merge exactly.
"""

from __future__ import annotations

import numba
import numpy as np

from sttrack.metrics.matching import (
    FIXED_POINT,
    matching_workspace,
    max_frame_sizes,
    sparse_max_matching,
)
from sttrack.metrics.sequence import ClassSequence, used_at_cutoff

H_TP, H_FN, H_FP, H_ASS = range(4)
"""Columns of the HOTA counts: TP, FN, FP and Σ_TP A(c) (fixed point), one row per α."""


@numba.njit(cache=True)
def _pair_index(edge_gt: np.ndarray, edge_pr: np.ndarray, gt_code: np.ndarray,
                pr_code: np.ndarray, n_pr_codes: int, use: np.ndarray) -> tuple[np.ndarray, int]:
    """Dense index of each used edge's (gt id, pred id) pair, -1 for unused edges."""
    keys = np.empty(len(edge_gt), np.int64)
    for e in range(len(edge_gt)):
        keys[e] = gt_code[edge_gt[e]] * n_pr_codes + pr_code[edge_pr[e]] if use[e] else -1
    uniq = np.unique(keys)
    out = np.empty(len(edge_gt), np.int64)
    start = 1 if len(uniq) and uniq[0] < 0 else 0
    for e in range(len(edge_gt)):
        out[e] = np.searchsorted(uniq, keys[e]) - start if use[e] else -1
    return out, len(uniq) - start


@numba.njit(cache=True)
def _identity_kernel(gt_off, gt_code, gt_use, n_gt_codes, pr_off, pr_code, pr_use, n_pr_codes,
                     edge_off, edge_gt, edge_pr, edge_iou, edge_use, idf1_ok, alphas):
    n_frames = len(gt_off) - 1
    n_alpha = len(alphas)
    pair, n_pairs = _pair_index(edge_gt, edge_pr, gt_code, pr_code, n_pr_codes, edge_use)
    pair_g = np.zeros(max(n_pairs, 1), np.int64)
    pair_p = np.zeros(max(n_pairs, 1), np.int64)
    potential = np.zeros(max(n_pairs, 1))
    id_count = np.zeros(max(n_pairs, 1), np.int64)
    gt_count = np.zeros(n_gt_codes, np.int64)
    pr_count = np.zeros(n_pr_codes, np.int64)
    n_gt = 0
    n_pr = 0
    max_g, max_p, max_e = max_frame_sizes(gt_off, pr_off, edge_off, n_frames)
    row_sum = np.zeros(max_g)
    col_sum = np.zeros(max_p)
    # Pass 1: id counts, IDF1 co-occurrence and HOTA's potential matches.
    for f in range(n_frames):
        g0 = gt_off[f]
        p0 = pr_off[f]
        for r in range(g0, gt_off[f + 1]):
            if gt_use[r]:
                gt_count[gt_code[r]] += 1
                n_gt += 1
        for r in range(p0, pr_off[f + 1]):
            if pr_use[r]:
                pr_count[pr_code[r]] += 1
                n_pr += 1
        for i in range(gt_off[f + 1] - g0):
            row_sum[i] = 0.0
        for j in range(pr_off[f + 1] - p0):
            col_sum[j] = 0.0
        for e in range(edge_off[f], edge_off[f + 1]):
            if edge_use[e]:
                row_sum[edge_gt[e] - g0] += edge_iou[e]
                col_sum[edge_pr[e] - p0] += edge_iou[e]
        for e in range(edge_off[f], edge_off[f + 1]):
            if not edge_use[e]:
                continue
            q = pair[e]
            pair_g[q] = gt_code[edge_gt[e]]
            pair_p[q] = pr_code[edge_pr[e]]
            s = edge_iou[e]
            denom = row_sum[edge_gt[e] - g0] + col_sum[edge_pr[e] - p0] - s
            if denom > np.finfo(np.float64).eps:
                potential[q] += s / denom
            if idf1_ok[e]:
                id_count[q] += 1
    # IDF1: maximum co-occurrence over one-to-one id assignments.
    n_id_edges = 0
    for q in range(n_pairs):
        if id_count[q] > 0:
            n_id_edges += 1
    ir = np.empty(n_id_edges, np.int64)
    ic = np.empty(n_id_edges, np.int64)
    iw = np.empty(n_id_edges)
    k = 0
    for q in range(n_pairs):
        if id_count[q] > 0:
            ir[k] = pair_g[q]
            ic[k] = pair_p[q]
            iw[k] = id_count[q]
            k += 1
    mc = np.full(n_gt_codes, -1, np.int64)
    mr = np.full(n_pr_codes, -1, np.int64)
    me = np.full(n_gt_codes, -1, np.int64)
    sparse_max_matching(n_gt_codes, n_pr_codes, ir, ic, iw, n_id_edges, mc, mr, me,
                        matching_workspace(n_gt_codes, n_pr_codes))
    idtp = 0
    for g in range(n_gt_codes):
        if me[g] >= 0:
            idtp += int(iw[me[g]])
    identity = np.array([idtp, n_gt - idtp, n_pr - idtp], np.int64)
    # HOTA pass 2: per-frame matching on global alignment × similarity.
    align = np.zeros(max(n_pairs, 1))
    for q in range(n_pairs):
        align[q] = potential[q] / (gt_count[pair_g[q]] + pr_count[pair_p[q]] - potential[q])
    matches = np.zeros((n_alpha, max(n_pairs, 1)), np.int64)
    hota = np.zeros((n_alpha, 4), np.int64)
    er = np.empty(max_e, np.int64)
    ec = np.empty(max_e, np.int64)
    ew = np.empty(max_e)
    eidx = np.empty(max_e, np.int64)
    m_col = np.empty(max_g, np.int64)
    m_row = np.empty(max_p, np.int64)
    m_edge = np.empty(max_g, np.int64)
    eps = np.finfo(np.float64).eps
    work = matching_workspace(max_g, max_p)
    for f in range(n_frames):
        g0 = gt_off[f]
        p0 = pr_off[f]
        ng = gt_off[f + 1] - g0
        npr = pr_off[f + 1] - p0
        n_use_g = 0
        n_use_p = 0
        for r in range(g0, g0 + ng):
            if gt_use[r]:
                n_use_g += 1
        for r in range(p0, p0 + npr):
            if pr_use[r]:
                n_use_p += 1
        n = 0
        for e in range(edge_off[f], edge_off[f + 1]):
            if edge_use[e]:
                w = align[pair[e]] * edge_iou[e]
                if w > 0.0:
                    er[n] = edge_gt[e] - g0
                    ec[n] = edge_pr[e] - p0
                    ew[n] = w
                    eidx[n] = e
                    n += 1
        for i in range(ng):
            m_col[i] = -1
            m_edge[i] = -1
        for j in range(npr):
            m_row[j] = -1
        if n:
            sparse_max_matching(ng, npr, er, ec, ew, n, m_col, m_row, m_edge, work)
        for a in range(n_alpha):
            tp = 0
            for i in range(ng):
                if m_edge[i] >= 0:
                    e = eidx[m_edge[i]]
                    if edge_iou[e] >= alphas[a] - eps:
                        tp += 1
                        matches[a, pair[e]] += 1
            hota[a, H_TP] += tp
            hota[a, H_FN] += n_use_g - tp
            hota[a, H_FP] += n_use_p - tp
    for a in range(n_alpha):
        total = 0.0
        for q in range(n_pairs):
            c = matches[a, q]
            if c > 0:
                total += c * c / max(1, gt_count[pair_g[q]] + pr_count[pair_p[q]] - c)
        hota[a, H_ASS] = np.int64(np.round(total * FIXED_POINT))
    return identity, hota


def identity_counts(seq: ClassSequence, cutoff: float, alphas: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """IDF1 and HOTA counts of one sequence at one score cutoff.

    Args:
        seq: the sequence; gts that do not count at the level are left out, preds with a score
            below ``cutoff`` too, and so are repeats of an id within a frame among the preds
            passing the cutoff (the first in file order is used).
        cutoff: score cutoff (compared in float32, like the scores).
        alphas: (A,) HOTA localisation thresholds.

    Returns:
        ``identity`` (3,) int64 IDTP, IDFN, IDFP and ``hota`` (A, 4) int64 (columns ``H_*``).
    """
    gt_use = seq.gt_counts.astype(bool)
    pr_use = used_at_cutoff(seq.pr_off, seq.pr_code, seq.pr_score, cutoff)
    edge_use = gt_use[seq.edge_gt] & pr_use[seq.edge_pr] if len(seq.edge_gt) else np.zeros(0, bool)
    return _identity_kernel(
        seq.gt_off, seq.gt_code, gt_use, seq.n_gt_codes, seq.pr_off, seq.pr_code, pr_use,
        seq.n_pr_codes, seq.edge_off, seq.edge_gt, seq.edge_pr, seq.edge_iou, edge_use,
        seq.edge_ok & edge_use, np.asarray(alphas, np.float64))


def idf1_from_counts(identity: np.ndarray) -> float:
    """IDF1 from (IDTP, IDFN, IDFP); 0 when there is nothing."""
    idtp, idfn, idfp = (int(x) for x in identity)
    denom = 2 * idtp + idfn + idfp
    return 2 * idtp / denom if denom else 0.0


def hota_from_counts(hota: np.ndarray) -> dict[str, float]:
    """HOTA, DetA, AssA (means over α) from summed (A, 4) counts, as TrackEval combines them."""
    tp = hota[:, H_TP].astype(np.float64)
    fn = hota[:, H_FN].astype(np.float64)
    fp = hota[:, H_FP].astype(np.float64)
    ass = hota[:, H_ASS].astype(np.float64) / FIXED_POINT
    det_a = tp / np.maximum(1.0, tp + fn + fp)
    ass_a = ass / np.maximum(1.0, tp)
    hota_a = np.sqrt(det_a * ass_a)
    return {"hota": float(hota_a.mean()), "deta": float(det_a.mean()),
            "assa": float(ass_a.mean())}
