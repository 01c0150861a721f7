"""Vectorised track life cycle: birth, confirmation, coasting with score decay, death.

Rules (as in AB3DMOT / SimpleTrack, per frame, after association):

- **Birth**: an unmatched detection with score >= ``birth_score`` starts a tentative track.
- **Confirmation**: a track is confirmed once it has ``min_hits`` updates (its birth counts as
  one). During a segment's first ``min_hits - 1`` frames new tracks are confirmed at once, so the
  start of a segment is not lost (AB3DMOT's rule).
- **Coasting**: a track without a detection this frame is predicted forward, its score multiplied
  by ``score_decay`` for each missed frame; it dies after more than ``max_age`` consecutive misses.
  A tentative track dies at its first miss.
- **Output**: only confirmed tracks are written; coasted ones only while they have missed at most
  ``max_coast_output`` frames.
- **Score** of a track: ``score_smoothing`` * previous + (1 - ``score_smoothing``) * detection
  score on each update.

Track ids come from a counter owned by the :class:`Lifecycle` instance (never global) and restart
at :meth:`Lifecycle.reset`. All state is struct-of-arrays over the M live tracks; the tracker keeps
its own per-track arrays aligned by applying the masks/orders returned here.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from sttrack.types import FrozenConfig


@dataclasses.dataclass(frozen=True)
class LifecycleConfig(FrozenConfig):
    """Life-cycle thresholds (see the module docstring).

    Attributes:
        birth_score: minimum detection score to start a track.
        min_hits: updates needed before a track is output.
        max_age: consecutive missed frames after which a track dies.
        max_coast_output: a confirmed track is output while it has missed at most this many frames.
        score_decay: factor applied to a track's score per missed frame.
        score_smoothing: weight of the previous score in the per-update score average.
    """

    birth_score: float = 0.5
    min_hits: int = 2
    max_age: int = 3
    max_coast_output: int = 3
    score_decay: float = 0.8
    score_smoothing: float = 0.0

    def __post_init__(self) -> None:
        if self.min_hits < 1:
            raise ValueError("min_hits must be >= 1")
        if self.max_age < 0 or self.max_coast_output < 0:
            raise ValueError("max_age and max_coast_output must be >= 0")
        if not 0.0 <= self.score_decay <= 1.0 or not 0.0 <= self.score_smoothing < 1.0:
            raise ValueError("score_decay must be in [0, 1] and score_smoothing in [0, 1)")


class Lifecycle:
    """Life-cycle bookkeeping of the M live tracks of one tracker instance.

    Attributes:
        ids: (M,) int64 track ids (unique within a segment).
        id_str: (M,) object array of the ids as str (what is written).
        types: (M,) int8 object types.
        scores: (M,) float64 track scores.
        hits: (M,) int64 number of updates (birth included).
        misses: (M,) int64 consecutive frames without a detection.
        age: (M,) int64 frames since birth.
        confirmed: (M,) bool.
    """

    def __init__(self, config: LifecycleConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Drops every track and restarts the id counter and frame count."""
        self.ids = np.zeros(0, np.int64)
        self.id_str = np.zeros(0, object)
        self.types = np.zeros(0, np.int8)
        self.scores = np.zeros(0, np.float64)
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.age = np.zeros(0, np.int64)
        self.confirmed = np.zeros(0, bool)
        self.next_id = 0
        self.frame_count = 0

    def __len__(self) -> int:
        return len(self.ids)

    def update(self, matched: np.ndarray, det_scores: np.ndarray) -> None:
        """Records this frame's association: matched tracks are updated, the others coast.

        Call once per frame, after association and before :meth:`birth`.

        Args:
            matched: (K,) indices of the tracks that got a detection.
            det_scores: (K,) scores of those detections.
        """
        c = self.config
        self.frame_count += 1
        weighted = (1.0 - c.score_smoothing) * np.asarray(det_scores)  # numpy's dtype rules
        _record(np.asarray(matched), weighted, self.hits, self.misses, self.scores,
                self.confirmed, self.age, c.score_smoothing, c.score_decay, c.min_hits)

    def birth(self, types: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """Appends new tentative tracks (the caller filters by ``birth_score`` first).

        Args:
            types: (B,) object types.
            scores: (B,) detection scores.

        Returns:
            (B,) indices of the new tracks (they are appended at the end).
        """
        b = len(types)
        start = len(self)
        early = self.frame_count <= self.config.min_hits - 1 or self.config.min_hits <= 1
        (self.ids, self.types, self.scores, self.hits, self.misses, self.age,
         self.confirmed) = _appended(self.ids, self.types, self.scores, self.hits, self.misses,
                                     self.age, self.confirmed, self.next_id,
                                     np.asarray(types, np.int8), np.asarray(scores, np.float64),
                                     early)
        self.id_str = np.concatenate([self.id_str, self.ids[start:].astype(str).astype(object)])
        self.next_id += b
        return np.arange(start, start + b)

    def birth_mask(self, scores: np.ndarray) -> np.ndarray:
        """(B,) bool: which unmatched detections (by score) may start a track."""
        return np.asarray(scores) >= self.config.birth_score  # type: ignore[no-any-return]

    def alive(self) -> np.ndarray:
        """(M,) bool: tracks that survive this frame."""
        return _alive(self.misses, self.confirmed, self.config.max_age)  # type: ignore[no-any-return]

    def compact(self) -> np.ndarray:
        """Removes dead tracks.

        Returns:
            (M,) bool mask of the kept tracks, to apply to the tracker's own per-track arrays.
        """
        c = self.config
        (keep, self.ids, self.types, self.scores, self.hits, self.misses, self.age,
         self.confirmed) = _compacted(self.ids, self.types, self.scores, self.hits, self.misses,
                                      self.age, self.confirmed, c.max_age)
        self.id_str = self.id_str[keep]
        return keep  # type: ignore[no-any-return]

    def output_mask(self) -> np.ndarray:
        """(M,) bool: tracks to write this frame (confirmed, not coasted too long)."""
        return self.confirmed & (self.misses <= self.config.max_coast_output)  # type: ignore[no-any-return]

    def id_strings(self, index: np.ndarray) -> np.ndarray:
        """(K,) object array of str ids of the given tracks."""
        return self.id_str[index]  # type: ignore[no-any-return]


# ---------------------------------------------------------------------------------------------
# Compiled bookkeeping: a handful of small arrays per frame, where numpy's per-call cost would
# dominate. Each kernel does what the numpy expression in its docstring does, value for value.


@numba.njit(cache=True)
def _alive(misses: np.ndarray, confirmed: np.ndarray, max_age: int) -> np.ndarray:
    """(M,) bool: not (more than ``max_age`` misses, or a miss before confirmation)."""
    keep = np.empty(len(misses), np.bool_)
    for i in range(len(misses)):
        keep[i] = not (misses[i] > max_age or (not confirmed[i] and misses[i] > 0))
    return keep


@numba.njit(cache=True)
def _record(matched: np.ndarray, weighted: np.ndarray, hits: np.ndarray, misses: np.ndarray,
            scores: np.ndarray, confirmed: np.ndarray, age: np.ndarray, smoothing: float,
            decay: float, min_hits: int) -> None:
    """Records one frame's matches in place.

    ``age += 1``; matched tracks get ``misses = 0``, ``hits += 1``,
    ``scores = smoothing * scores + weighted``; the others ``misses += 1``, ``scores *= decay``;
    then ``confirmed |= hits >= min_hits``.
    """
    m = len(hits)
    hit = np.zeros(m, np.bool_)
    fresh = np.empty(len(matched))
    for k in range(len(matched)):
        hit[matched[k]] = True
        fresh[k] = smoothing * scores[matched[k]] + weighted[k]  # all read before any write
    for k in range(len(matched)):
        scores[matched[k]] = fresh[k]
    for i in range(m):
        age[i] += 1
        if hit[i]:
            misses[i] = 0
            hits[i] += 1
        else:
            misses[i] += 1
            scores[i] *= decay
        if hits[i] >= min_hits:
            confirmed[i] = True


@numba.njit(cache=True)
def _compacted(ids: np.ndarray, types: np.ndarray, scores: np.ndarray, hits: np.ndarray,
               misses: np.ndarray, age: np.ndarray, confirmed: np.ndarray, max_age: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                          np.ndarray, np.ndarray]:
    """``keep`` (:meth:`Lifecycle.alive`) and every array indexed by it."""
    m = len(ids)
    keep = _alive(misses, confirmed, max_age)
    k = 0
    for i in range(m):
        k += keep[i]
    out_ids = np.empty(k, ids.dtype)
    out_types = np.empty(k, types.dtype)
    out_scores = np.empty(k, scores.dtype)
    out_hits = np.empty(k, hits.dtype)
    out_misses = np.empty(k, misses.dtype)
    out_age = np.empty(k, age.dtype)
    out_confirmed = np.empty(k, confirmed.dtype)
    k = 0
    for i in range(m):
        if keep[i]:
            out_ids[k] = ids[i]
            out_types[k] = types[i]
            out_scores[k] = scores[i]
            out_hits[k] = hits[i]
            out_misses[k] = misses[i]
            out_age[k] = age[i]
            out_confirmed[k] = confirmed[i]
            k += 1
    return keep, out_ids, out_types, out_scores, out_hits, out_misses, out_age, out_confirmed


@numba.njit(cache=True)
def _appended(ids: np.ndarray, types: np.ndarray, scores: np.ndarray, hits: np.ndarray,
              misses: np.ndarray, age: np.ndarray, confirmed: np.ndarray, next_id: int,
              new_types: np.ndarray, new_scores: np.ndarray, early: bool
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                         np.ndarray]:
    """Every array with B new tentative tracks appended (ids ``next_id ..``, one hit, age 0)."""
    m = len(ids)
    n = m + len(new_types)
    out_ids = np.empty(n, ids.dtype)
    out_types = np.empty(n, types.dtype)
    out_scores = np.empty(n, scores.dtype)
    out_hits = np.empty(n, hits.dtype)
    out_misses = np.empty(n, misses.dtype)
    out_age = np.empty(n, age.dtype)
    out_confirmed = np.empty(n, confirmed.dtype)
    out_ids[:m] = ids
    out_types[:m] = types
    out_scores[:m] = scores
    out_hits[:m] = hits
    out_misses[:m] = misses
    out_age[:m] = age
    out_confirmed[:m] = confirmed
    for k in range(len(new_types)):
        out_ids[m + k] = next_id + k
        out_types[m + k] = new_types[k]
        out_scores[m + k] = new_scores[k]
        out_hits[m + k] = 1
        out_misses[m + k] = 0
        out_age[m + k] = 0
        out_confirmed[m + k] = early
    return out_ids, out_types, out_scores, out_hits, out_misses, out_age, out_confirmed
