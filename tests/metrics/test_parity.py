"""Parity with py-motmetrics (CLEAR MOT, IDF1) and TrackEval (HOTA, IDF1)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sttrack.metrics.identity import hota_from_counts, identity_counts, idf1_from_counts
from sttrack.metrics.sequence import ClassSequence

from .helpers import counts_of

mm = pytest.importorskip("motmetrics")
ALPHAS = np.round(np.arange(1, 20) * 0.05, 2)


def iou_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (N, 4) and (M, 4) boxes x, y, w, h."""
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, :2] + a[:, None, 2:], b[None, :, :2] + b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=2)
    union = np.prod(a[:, 2:], 1)[:, None] + np.prod(b[:, 2:], 1)[None] - inter
    return inter / union


def random_frames(seed: int, n_frames: int = 40, shared_preds: bool = True):
    """Random 2D tracking sequence: gts that move, appear and vanish; noisy preds whose ids
    switch; false positives. Returns per frame (gt_ids, pred_ids, similarity)."""
    rng = np.random.default_rng(seed)
    n_obj = 8
    start = rng.integers(0, n_frames // 2, n_obj)
    stop = start + rng.integers(5, n_frames, n_obj)
    pos = rng.uniform(0, 30, (n_obj, 2))
    vel = rng.normal(0, 0.4, (n_obj, 2))
    track_of = np.arange(n_obj)
    next_track = n_obj
    frames = []
    for f in range(n_frames):
        present = np.flatnonzero((start <= f) & (f < stop) & (rng.uniform(size=n_obj) > 0.05))
        gt = np.column_stack([pos[present] + vel[present] * f, np.full((len(present), 2), 3.0)])
        pids, pboxes = [], []
        for k, o in enumerate(present):
            if rng.uniform() < 0.08:
                if shared_preds and rng.uniform() < 0.5:
                    track_of[o] = track_of[rng.integers(n_obj)]
                else:
                    track_of[o] = next_track
                    next_track += 1
            if rng.uniform() < 0.85 and track_of[o] not in pids:
                pids.append(int(track_of[o]))
                pboxes.append(gt[k] + np.r_[rng.normal(0, 0.6, 2), rng.normal(0, 0.2, 2)])
        for _ in range(rng.poisson(0.7)):
            pids.append(int(1000 + rng.integers(5)))
            pboxes.append(np.r_[rng.uniform(0, 30, 2), 3.0, 3.0])
        pids_u, first = np.unique(pids, return_index=True) if pids else ([], [])
        pb = np.array(pboxes)[first] if len(pids) else np.zeros((0, 4))
        sim = iou_2d(gt, pb) if len(gt) and len(pb) else np.zeros((len(gt), len(pb)))
        frames.append(([int(i) for i in present], [int(i) for i in pids_u], sim))
    return frames


def motmetrics_summary(frames, threshold=0.5):
    acc = mm.MOTAccumulator(auto_id=True)
    for gids, pids, sim in frames:
        dist = np.where(sim >= threshold, 1.0 - sim, np.nan)
        acc.update(gids, pids, dist)
    mh = mm.metrics.create()
    s = mh.compute(acc, metrics=["num_false_positives", "num_misses", "num_switches", "mota",
                                 "idf1", "num_objects"], name="x")
    return {k: float(s[k].iloc[0]) for k in s.columns}


@pytest.mark.parametrize("seed", range(12), ids=[f"seed {s}" for s in range(12)])
def test_motmetrics_random_compat_mode_identical(seed):
    frames = random_frames(seed)
    ref = motmetrics_summary(frames)
    got = counts_of(ClassSequence.from_similarity(frames, 0.5), motmetrics_compat=True)
    assert (got["fp"], got["miss"], got["mismatch"]) == (
        ref["num_false_positives"], ref["num_misses"], ref["num_switches"])


@pytest.mark.parametrize("seed", range(12), ids=[f"seed {s}" for s in range(12)])
def test_motmetrics_random_waymo_mode(seed):
    """Waymo's rules: the same FP and misses; the same switches when no pred id ever moves to
    another gt (so no GT eviction and no forgotten memory can occur)."""
    frames = random_frames(seed, shared_preds=False)
    ref = motmetrics_summary(frames)
    got = counts_of(ClassSequence.from_similarity(frames, 0.5))
    assert (got["fp"], got["miss"], got["mismatch"]) == (
        ref["num_false_positives"], ref["num_misses"], ref["num_switches"])
    assert got["num_gt"] == ref["num_objects"]


def _tud(name):
    base = os.path.join(os.path.dirname(mm.__file__), "data", name)
    if not os.path.isdir(base):
        pytest.skip(f"motmetrics wheel ships no {name}")
    gt = np.loadtxt(os.path.join(base, "gt.txt"), delimiter=",")
    dt = np.loadtxt(os.path.join(base, "test.txt"), delimiter=",")
    frames = []
    for f in np.unique(np.concatenate([gt[:, 0], dt[:, 0]])):
        g = gt[gt[:, 0] == f]
        t = dt[dt[:, 0] == f]
        frames.append((list(g[:, 1].astype(int)), list(t[:, 1].astype(int)),
                       iou_2d(g[:, 2:6], t[:, 2:6])))
    return ClassSequence.from_similarity(frames, 0.5)


@pytest.mark.parametrize(("name", "mota", "idf1", "waymo_mismatches"), [
    ("TUD-Campus", 0.526462, 0.557659, 6),
    ("TUD-Stadtmitte", 0.564014, 0.644619, 5),
], ids=["TUD-Campus", "TUD-Stadtmitte"])
def test_motchallenge_data(name, mota, idf1, waymo_mismatches):
    seq = _tud(name)
    c = counts_of(seq, motmetrics_compat=True)
    assert 1 - (c["fp"] + c["miss"] + c["mismatch"]) / c["num_gt"] == pytest.approx(mota, abs=1e-6)
    identity, _ = identity_counts(seq, 0.0, ALPHAS)
    assert idf1_from_counts(identity) == pytest.approx(idf1, abs=1e-6)
    # Waymo's rules forget a gt whose track was taken by another gt: fewer mismatches there.
    w = counts_of(seq)
    assert (w["fp"], w["miss"]) == (c["fp"], c["miss"])
    assert w["mismatch"] == waymo_mismatches


def _trackeval_data(frames):
    gt_names = sorted({g for f in frames for g in f[0]})
    pr_names = sorted({p for f in frames for p in f[1]})
    return {
        "num_timesteps": len(frames),
        "num_gt_ids": len(gt_names), "num_tracker_ids": len(pr_names),
        "num_gt_dets": sum(len(f[0]) for f in frames),
        "num_tracker_dets": sum(len(f[1]) for f in frames),
        "gt_ids": [np.array([gt_names.index(g) for g in f[0]], int) for f in frames],
        "tracker_ids": [np.array([pr_names.index(p) for p in f[1]], int) for f in frames],
        "similarity_scores": [np.asarray(f[2], float) for f in frames],
    }


@pytest.mark.parametrize("seed", range(8), ids=[f"seed {s}" for s in range(8)])
def test_trackeval_hota_and_idf1(seed):
    trackeval = pytest.importorskip("trackeval")
    frames = random_frames(seed)
    data = _trackeval_data(frames)
    ref_hota = trackeval.metrics.HOTA().eval_sequence(data)
    ref_id = trackeval.metrics.Identity().eval_sequence(data)
    identity, hota = identity_counts(ClassSequence.from_similarity(frames, 0.5), 0.0, ALPHAS)
    got = hota_from_counts(hota)
    assert got["hota"] == pytest.approx(float(np.mean(ref_hota["HOTA"])), abs=1e-9)
    assert got["deta"] == pytest.approx(float(np.mean(ref_hota["DetA"])), abs=1e-9)
    assert got["assa"] == pytest.approx(float(np.mean(ref_hota["AssA"])), abs=1e-9)
    assert idf1_from_counts(identity) == pytest.approx(float(ref_id["IDF1"]), abs=1e-12)
    assert list(identity) == [ref_id["IDTP"], ref_id["IDFN"], ref_id["IDFP"]]


def test_trackeval_combined_sequences():
    """Summed counts of several sequences equal TrackEval's combine_sequences."""
    trackeval = pytest.importorskip("trackeval")
    metric = trackeval.metrics.HOTA()
    per_seq, total = {}, np.zeros((len(ALPHAS), 4), np.int64)
    for seed in range(3):
        frames = random_frames(100 + seed)
        per_seq[seed] = metric.eval_sequence(_trackeval_data(frames))
        total += identity_counts(ClassSequence.from_similarity(frames, 0.5), 0.0, ALPHAS)[1]
    ref = metric.combine_sequences(per_seq)
    assert hota_from_counts(total)["hota"] == pytest.approx(float(np.mean(ref["HOTA"])), abs=1e-9)
