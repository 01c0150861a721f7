"""Small builders for metric tests: sequences from similarity matrices, segments from boxes."""

from __future__ import annotations

import numpy as np

from sttrack.data.io import BoxTable
from sttrack.data.schema import TableKind
from sttrack.metrics.clear import float32_cutoffs
from sttrack.metrics.matching import (
    F_FP,
    F_MATCHES,
    F_MISMATCH,
    F_MISS,
    F_NUM_GT,
    sweep,
)
from sttrack.metrics.sequence import ClassSequence


def counts_of(seq: ClassSequence, cutoff: float = 0.0, state: bool = False,
              motmetrics_compat: bool = False) -> dict[str, int]:
    """CLEAR counts of a sequence at one cutoff."""
    ok = seq.edge_state_ok if state else seq.edge_ok
    acc = sweep(seq.gt_off, seq.gt_code, seq.gt_counts, seq.gt_speed_bin, seq.n_gt_codes,
                seq.pr_off, seq.pr_code, seq.pr_score, seq.n_pr_codes, seq.edge_off,
                seq.edge_gt, seq.edge_pr, seq.edge_iou, ok, seq.edge_err, seq.edge_large,
                float32_cutoffs([cutoff]), motmetrics_compat)[0]
    return {"num_gt": int(acc[F_NUM_GT]), "matches": int(acc[F_MATCHES]), "fp": int(acc[F_FP]),
            "miss": int(acc[F_MISS]), "mismatch": int(acc[F_MISMATCH])}


def seq_from(frames, threshold=0.5, scores=None):
    """frames: per frame (gt_ids, pred_ids, {(gt, pred): similarity})."""
    mats = []
    for gids, pids, sims in frames:
        m = np.zeros((len(gids), len(pids)))
        for (g, p), s in sims.items():
            m[gids.index(g), pids.index(p)] = s
        mats.append((gids, pids, m))
    return ClassSequence.from_similarity(mats, threshold, scores)


def box(x, y=0.0, length=4.0, width=2.0, height=1.5, yaw=0.0, z=0.0):
    return [x, y, z, length, width, height, yaw]


def labels_table(rows):
    """rows: (t, id, type, box, speed, accel, points, difficulty)."""
    n = len(rows)
    if n == 0:
        return BoxTable.empty(TableKind.LABELS)
    return BoxTable.from_columns(
        TableKind.LABELS, [r[0] for r in rows], np.array([r[3] for r in rows]),
        [r[2] for r in rows], object_ids=[r[1] for r in rows],
        speed=np.array([r[4] for r in rows], float).reshape(n, 2),
        accel=np.array([r[5] for r in rows], float).reshape(n, 2),
        num_lidar_points=np.array([r[6] for r in rows]), difficulty=np.array([r[7] for r in rows]))


def tracks_table(rows):
    """rows: (t, id, type, box, score, speed, accel)."""
    n = len(rows)
    if n == 0:
        return BoxTable.empty(TableKind.TRACKS)
    return BoxTable.from_columns(
        TableKind.TRACKS, [r[0] for r in rows], np.array([r[3] for r in rows]),
        [r[2] for r in rows], object_ids=[r[1] for r in rows],
        scores=np.array([r[4] for r in rows], np.float32),
        speed=np.array([r[5] for r in rows], float).reshape(n, 2),
        accel=np.array([r[6] for r in rows], float).reshape(n, 2))
