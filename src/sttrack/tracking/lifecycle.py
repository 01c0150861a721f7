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
        self.age += 1
        hit = np.zeros(len(self), bool)
        hit[matched] = True
        self.misses = np.where(hit, 0, self.misses + 1)
        self.hits[matched] += 1
        self.scores[matched] = (c.score_smoothing * self.scores[matched]
                                + (1.0 - c.score_smoothing) * det_scores)
        self.scores[~hit] *= c.score_decay
        self.confirmed |= self.hits >= c.min_hits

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
        new_ids = self.next_id + np.arange(b, dtype=np.int64)
        self.ids = np.concatenate([self.ids, new_ids])
        self.id_str = np.concatenate([self.id_str, new_ids.astype(str).astype(object)])
        self.next_id += b
        self.types = np.concatenate([self.types, np.asarray(types, np.int8)])
        self.scores = np.concatenate([self.scores, np.asarray(scores, np.float64)])
        self.hits = np.concatenate([self.hits, np.ones(b, np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(b, np.int64)])
        self.age = np.concatenate([self.age, np.zeros(b, np.int64)])
        early = self.frame_count <= self.config.min_hits - 1 or self.config.min_hits <= 1
        self.confirmed = np.concatenate([self.confirmed, np.full(b, early)])
        return np.arange(start, start + b)

    def birth_mask(self, scores: np.ndarray) -> np.ndarray:
        """(B,) bool: which unmatched detections (by score) may start a track."""
        return np.asarray(scores) >= self.config.birth_score  # type: ignore[no-any-return]

    def alive(self) -> np.ndarray:
        """(M,) bool: tracks that survive this frame."""
        dead = self.misses > self.config.max_age
        dead |= ~self.confirmed & (self.misses > 0)
        return ~dead  # type: ignore[no-any-return]

    def compact(self) -> np.ndarray:
        """Removes dead tracks.

        Returns:
            (M,) bool mask of the kept tracks, to apply to the tracker's own per-track arrays.
        """
        keep = self.alive()
        for name in ("ids", "id_str", "types", "scores", "hits", "misses", "age", "confirmed"):
            setattr(self, name, getattr(self, name)[keep])
        return keep

    def output_mask(self) -> np.ndarray:
        """(M,) bool: tracks to write this frame (confirmed, not coasted too long)."""
        return self.confirmed & (self.misses <= self.config.max_coast_output)  # type: ignore[no-any-return]

    def id_strings(self, index: np.ndarray) -> np.ndarray:
        """(K,) object array of str ids of the given tracks."""
        return self.id_str[index]  # type: ignore[no-any-return]
