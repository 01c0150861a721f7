"""Property tests of the one-pass sweep: it must equal independent passes at each cutoff."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sttrack.metrics.clear import clear_counts, float32_cutoffs
from sttrack.metrics.matching import F_FP, F_MATCHES, F_MISMATCH, F_MISS, F_NUM_GT, NUM_FIELDS
from sttrack.metrics.sequence import ClassSequence

from .helpers import counts_of


@st.composite
def sequences(draw):
    """Random frames over few ids (so that ids move between gts and components get complex)."""
    n_frames = draw(st.integers(1, 8))
    frames, scores = [], []
    for _ in range(n_frames):
        gids = draw(st.lists(st.integers(0, 4), max_size=4, unique=True))
        pids = draw(st.lists(st.integers(0, 5), max_size=5, unique=True))
        sim = np.array(draw(st.lists(
            st.sampled_from([0.0, 0.0, 0.3, 0.5, 0.6, 0.75, 0.9, 1.0]),
            min_size=len(gids) * len(pids), max_size=len(gids) * len(pids))), float)
        frames.append((gids, pids, sim.reshape(len(gids), len(pids))))
        scores.append(np.array(draw(st.lists(st.sampled_from([0.1, 0.3, 0.5, 0.7, 0.95]),
                                             min_size=len(pids), max_size=len(pids)))))
    return frames, scores


CUTOFFS = (0.0, 0.2, 0.3, 0.31, 0.5, 0.6, 0.7, 0.96, 1.0)


@settings(max_examples=150, deadline=None)
@given(sequences())
def test_one_pass_sweep_equals_a_pass_per_cutoff(data):
    frames, scores = data
    seq = ClassSequence.from_similarity(frames, 0.5, scores)
    swept = clear_counts(seq, float32_cutoffs(CUTOFFS), 0)[0, 0]
    assert swept.shape == (len(CUTOFFS), NUM_FIELDS)
    for k, cut in enumerate(CUTOFFS):
        # The sequence without the preds below the cutoff, evaluated at cutoff 0.
        kept = [(g, [p for p, s in zip(ps, sc, strict=True) if np.float32(s) >= np.float32(cut)],
                 sim[:, [j for j, s in enumerate(sc) if np.float32(s) >= np.float32(cut)]])
                for (g, ps, sim), sc in zip(frames, scores, strict=True)]
        alone = counts_of(ClassSequence.from_similarity(kept, 0.5))
        got = {"num_gt": swept[k, F_NUM_GT], "matches": swept[k, F_MATCHES],
               "fp": swept[k, F_FP], "miss": swept[k, F_MISS], "mismatch": swept[k, F_MISMATCH]}
        assert got == alone, cut
        n_preds = sum(len(p) for _, p, _ in kept)
        assert alone["matches"] + alone["fp"] == n_preds
        assert alone["matches"] + alone["miss"] == alone["num_gt"]


@settings(max_examples=100, deadline=None)
@given(sequences(), st.randoms(use_true_random=False))
def test_renaming_and_reordering_ids_changes_nothing(data, rnd):
    """New names (so new id codes) and a shuffled row order within each frame. Similarities
    get a tiny id-independent jitter so that no two assignments tie."""
    frames, scores = data
    def jitter(g, p):  # a hash of the two ids, so that no two assignments tie
        x = np.sin(np.add.outer(12.9898 * np.asarray(g, float), 78.233 * np.asarray(p, float)))
        return 1e-6 * np.mod(x * 43758.5453, 1.0)

    jittered = [(g, p, np.where(sim > 0, sim - jitter(g, p), 0)) for g, p, sim in frames]
    gmap = {g: f"gt-{n}" for g, n in enumerate(rnd.sample(range(1000), 5))}
    pmap = {p: f"pr-{n}" for p, n in enumerate(rnd.sample(range(1000), 6))}
    shuffled, shuffled_scores = [], []
    for (gs, ps, sim), sc in zip(jittered, scores, strict=True):
        gi = rnd.sample(range(len(gs)), len(gs))
        pi = rnd.sample(range(len(ps)), len(ps))
        shuffled.append(([gmap[gs[i]] for i in gi], [pmap[ps[j]] for j in pi],
                         sim[np.ix_(gi, pi)] if len(gi) and len(pi) else sim[gi][:, pi]))
        shuffled_scores.append(np.asarray(sc)[pi])
    a = clear_counts(ClassSequence.from_similarity(jittered, 0.5, scores),
                     float32_cutoffs(CUTOFFS), 0)
    b = clear_counts(ClassSequence.from_similarity(shuffled, 0.5, shuffled_scores),
                     float32_cutoffs(CUTOFFS), 0)
    assert np.array_equal(a, b)


@st.composite
def sequences_with_repeated_ids(draw):
    """Random frames in which a pred id may occur several times in a frame (a malformed
    tracker), with scores on a coarse grid so that many of them equal a cutoff."""
    n_frames = draw(st.integers(1, 7))
    frames, scores = [], []
    for _ in range(n_frames):
        gids = draw(st.lists(st.integers(0, 3), max_size=4, unique=True))
        pids = draw(st.lists(st.integers(0, 3), max_size=6))
        sim = np.array(draw(st.lists(
            st.sampled_from([0.0, 0.0, 0.3, 0.5, 0.6, 0.75, 0.9, 1.0]),
            min_size=len(gids) * len(pids), max_size=len(gids) * len(pids))), float)
        frames.append((gids, pids, sim.reshape(len(gids), len(pids))))
        scores.append(np.array(draw(st.lists(st.sampled_from([0.1, 0.3, 0.31, 0.5, 0.7, 0.95]),
                                             min_size=len(pids), max_size=len(pids)))))
    return frames, scores


def _used_rows(pids, sc, cut):
    """Reference rule, written out: the preds passing ``cut``, then the first row of each id."""
    seen, keep = set(), []
    for j, (p, s) in enumerate(zip(pids, sc, strict=True)):
        if np.float32(s) >= np.float32(cut) and p not in seen:
            seen.add(p)
            keep.append(j)
    return keep


@settings(max_examples=150, deadline=None)
@given(sequences_with_repeated_ids())
def test_repeated_pred_ids_are_resolved_after_each_cutoff(data):
    """The one-pass sweep (and IDF1/HOTA at one cutoff) on a sequence with repeated pred ids
    equals an evaluation of, per cutoff, the preds passing it with each id's first row only."""
    from sttrack.metrics.identity import identity_counts

    frames, scores = data
    seq = ClassSequence.from_similarity(frames, 0.5, scores)
    swept = clear_counts(seq, float32_cutoffs(CUTOFFS), 0)[0]
    alphas = np.array([0.5, 0.75])
    for k, cut in enumerate(CUTOFFS):
        kept = []
        for (g, ps, sim), sc in zip(frames, scores, strict=True):
            rows = _used_rows(ps, sc, cut)
            kept.append((g, [ps[j] for j in rows], sim[:, rows]))
        alone_seq = ClassSequence.from_similarity(kept, 0.5)
        for metric in (0, 1):
            alone = counts_of(alone_seq, state=metric == 1)
            got = {"num_gt": swept[metric, k, F_NUM_GT], "matches": swept[metric, k, F_MATCHES],
                   "fp": swept[metric, k, F_FP], "miss": swept[metric, k, F_MISS],
                   "mismatch": swept[metric, k, F_MISMATCH]}
            assert got == alone, (cut, metric)
        ident, hota = identity_counts(seq, cut, alphas)
        ident_alone, hota_alone = identity_counts(alone_seq, 0.0, alphas)
        assert np.array_equal(ident, ident_alone) and np.array_equal(hota, hota_alone), cut
