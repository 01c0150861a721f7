"""Tuning a tracker's settings (``kf`` or ``stt``) on a labelled training split by coordinate descent.

The objective is the mean over the evaluated classes (those with ground truth) of
``(MOTA + S-MOTA) / 2`` at LEVEL_2 (each metric at its own best score cutoff, DESIGN §5), so a
setting that buys MOTA by ruining the states (or the reverse) does not win.

Search: the parameters of :data:`SEARCH_SPACE` are visited in order, each over its candidate
values with all others held at their current best; a candidate is kept only if it improves the
objective by more than ``min_gain``. ``rounds`` passes are made (a pass without any improvement
stops early). Segments are read once and tracked in memory; per-class parameters only change
their class's tracks, so the search is exact coordinate descent over a discrete grid.
Everything is deterministic: same data, same space, same result.

The same search serves every tracker: :func:`tune` takes the start config (its type gives the
config class), a search space (:data:`SEARCH_SPACE` for ``kf`` / ``state-head``,
:data:`STT_SEARCH_SPACE` for ``stt``; :data:`SPACES` by tracker name) and a factory that builds a
tracker from a config (default: :class:`KalmanTracker`).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sttrack.data.io import BoxTable, Segment
from sttrack.errors import InputError
from sttrack.tracking.base import Tracker, track_segment
from sttrack.tracking.kalman import KalmanTracker

Candidates = Callable[[Any], list[Any]]


def _scaled(*factors: float) -> Candidates:
    return lambda v: [float(f"{float(v) * f:.4g}") for f in factors]  # 4 significant digits


def _grid(*values: Any) -> Candidates:
    return lambda v: list(values)


_CLASS_SPACE: list[tuple[str, Candidates]] = [
    ("q", _scaled(0.25, 0.5, 2.0, 4.0)),
    ("r_pos", _scaled(0.5, 0.75, 1.5, 2.0)),
    ("p0_vel", _scaled(0.25, 0.5, 2.0)),
    ("p0_acc", _scaled(0.25, 0.5, 2.0)),
    ("giou_min", _grid(-0.9, -0.7, -0.5, -0.3, -0.1, 0.1, 0.3)),
    ("smooth_size", _grid(0.1, 0.2, 0.3, 0.5, 1.0)),
]

SEARCH_SPACE: list[tuple[str, Candidates]] = [
    ("motion_model", _grid("ca", "cv", "ctra")),
    ("high_score", _grid(0.3, 0.4, 0.5, 0.6, 0.7)),
    ("low_score", _grid(0.05, 0.1, 0.2, 0.3)),
    ("two_stage", _grid(True, False)),
    ("lifecycle.birth_score", _grid(0.3, 0.4, 0.5, 0.6, 0.7)),
    ("lifecycle.min_hits", _grid(1, 2, 3)),
    ("lifecycle.max_age", _grid(1, 2, 3, 5, 8, 12)),
    ("lifecycle.max_coast_output", _grid(0, 1, 2, 3, 5)),
    ("lifecycle.score_decay", _grid(0.5, 0.7, 0.8, 0.9)),
    *[(f"{c}.{name}", cand) for c in ("vehicle", "pedestrian", "cyclist")
      for name, cand in _CLASS_SPACE],
]
"""Dotted config keys and how to get their candidate values from the current one."""

def _per_class_floor(*values: float, classes: tuple[int, ...] = (0, 1)) -> Candidates:
    """Tuples that change one ``classes`` entry of (vehicle, pedestrian, cyclist) to each value."""
    def candidates(v: Any) -> list[Any]:
        v = tuple(float(x) for x in v)
        out = [tuple(x if j != i else val for j, x in enumerate(v)) for i in classes
               for val in values]
        return [c for c in dict.fromkeys(out) if c != v]
    return candidates


STT_SEARCH_SPACE: list[tuple[str, Candidates]] = [
    ("score_mode", _grid("detection", "association")),
    ("two_stage", _grid(True, False)),
    ("high_score", _grid(0.4, 0.5, 0.6, 0.7)),
    ("min_score", _grid(0.05, 0.1, 0.2, 0.3, 0.4)),
    ("class_min_score", _per_class_floor(0.0, 0.2, 0.3, 0.4, 0.5)),
    ("lifecycle.birth_score", _grid(0.5, 0.6, 0.7, 0.8)),
    ("class_birth_score", _per_class_floor(0.0, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9,
                                           classes=(0, 1, 2))),
    ("assoc_threshold", _grid(0.05, 0.1, 0.2, 0.3, 0.5)),
    ("birth_suppress_prob", _grid(0.0, 0.2, 0.5)),
    ("birth_min_dist_m", _grid(0.0, 1.0, 2.0)),
    ("lifecycle.min_hits", _grid(1, 2, 3)),
    ("lifecycle.max_age", _grid(4, 8, 12, 20, 30)),
    ("lifecycle.max_coast_output", _grid(0, 1, 2, 4, 6)),
    ("lifecycle.score_decay", _grid(0.3, 0.5, 0.8)),
    ("box_smoothing_frames", _grid(1, 3, 5, 8, 10)),
    ("size_smoothing", _grid(0.0, 0.05, 0.1, 0.2, 0.4)),
    ("size_grow_smoothing", _grid(0.0, 0.3, 0.5, 0.8)),
    ("position_smoothing", _grid(0.2, 0.3, 0.5, 0.7, 1.0)),
    ("motion_smoothing", _grid(0.3, 0.5, 0.7, 1.0)),
]
"""The ``stt`` tracker's association and life-cycle settings (the model is not touched)."""

SPACES: dict[str, list[tuple[str, Candidates]]] = {
    "kf": SEARCH_SPACE, "state-head": SEARCH_SPACE, "stt": STT_SEARCH_SPACE}
"""Search space per tracker name."""


def _get(d: dict[str, Any], key: str) -> Any:
    for part in key.split(".")[:-1]:
        d = d[part]
    return d[key.split(".")[-1]]


def _set(d: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(d)
    node = out
    for part in key.split(".")[:-1]:
        node = node[part]
    node[key.split(".")[-1]] = value
    return out


@dataclasses.dataclass(frozen=True)
class Trial:
    """One evaluated setting.

    Attributes:
        key: the changed parameter (``"start"`` for the initial config).
        value: its value.
        objective: mean over classes of (MOTA + S-MOTA) / 2.
        metrics: per class, ``{"mota": ..., "s_mota": ...}``.
        kept: whether it became the new best.
    """

    key: str
    value: Any
    objective: float
    metrics: dict[str, dict[str, float]]
    kept: bool


def score_config(config: Any, segments: Sequence[Segment], level: int = 2,
                 make_tracker: Callable[[Any], Tracker] = KalmanTracker,
                 ) -> tuple[float, dict[str, dict[str, float]]]:
    """Tracks the segments with a config and evaluates MOTA and S-MOTA.

    Args:
        config: the tracker config (e.g. :class:`KalmanConfig`).
        segments: labelled segments.
        level: difficulty level.
        make_tracker: builds the tracker from the config.

    Returns:
        The objective and per-class ``{"mota", "s_mota"}``.
    """
    from sttrack.metrics.evaluate import evaluate

    tracker = make_tracker(config)
    tracks = {seg.name: track_segment(tracker, seg)[0] for seg in segments}
    labels = {seg.name: seg.labels for seg in segments if seg.labels is not None}
    result = evaluate(labels, tracks, level=level, identity=False)
    metrics = {k: {"mota": float(v["mota"]), "s_mota": float(v["s_mota"])}
               for k, v in result.class_metrics(0).items()}
    if not metrics:
        raise InputError("no ground truth of a tracked class in the tuning segments")
    objective = float(np.mean([(m["mota"] + m["s_mota"]) / 2 for m in metrics.values()]))
    return objective, metrics


def tune(
    start: Any,
    segments: Sequence[Segment],
    *,
    rounds: int = 2,
    keys: Sequence[str] | None = None,
    min_gain: float = 1e-4,
    level: int = 2,
    progress: Callable[[Trial, float], None] | None = None,
    space: Sequence[tuple[str, Candidates]] = SEARCH_SPACE,
    make_tracker: Callable[[Any], Tracker] = KalmanTracker,
) -> tuple[Any, list[Trial]]:
    """Coordinate descent over a search space (see the module docstring).

    Args:
        start: the initial config (a :class:`KalmanConfig`, an ``STTConfig``, ...; its class
            builds the trial configs).
        segments: labelled training segments.
        rounds: passes over the parameters.
        keys: restrict the search to these dotted keys (default: all).
        min_gain: improvement needed to move.
        level: difficulty level of the evaluation.
        progress: called after each trial with the trial and the elapsed seconds.
        space: the dotted keys and candidates (:data:`SPACES` by tracker name).
        make_tracker: builds the tracker from a config.

    Returns:
        The best config and every trial, in order.
    """
    full = list(space)
    space = [(k, c) for k, c in full if keys is None or k in keys]
    unknown = sorted(set(keys or ()) - {k for k, _ in full})
    if unknown:
        raise InputError(f"unknown tuning key(s) {', '.join(unknown)}; known: "
                         f"{', '.join(k for k, _ in full)}")
    config_cls = type(start)
    if any(seg.labels is None for seg in segments):
        raise InputError("tuning needs labelled segments (the dataset has no labels/)")
    t0 = time.perf_counter()
    best = start.to_dict()
    best_obj, metrics = score_config(start, segments, level, make_tracker)
    trials = [Trial("start", None, best_obj, metrics, True)]
    if progress:
        progress(trials[-1], time.perf_counter() - t0)
    for _ in range(rounds):
        improved = False
        for key, candidates in space:
            current = _get(best, key)
            for value in candidates(current):
                if value == current:
                    continue
                trial_dict = _set(best, key, value)
                try:
                    cfg = config_cls.from_dict(trial_dict, where="tuning")
                except InputError:
                    continue  # an inconsistent combination (e.g. low_score > high_score)
                obj, metrics = score_config(cfg, segments, level, make_tracker)
                kept = obj > best_obj + min_gain
                trials.append(Trial(key, value, obj, metrics, kept))
                if progress:
                    progress(trials[-1], time.perf_counter() - t0)
                if kept:
                    best, best_obj, current, improved = trial_dict, obj, value, True
        if not improved:
            break
    return config_cls.from_dict(best, where="tuning"), trials


def head_segment(segment: Segment, frames: int) -> Segment:
    """The segment's first ``frames`` frames (detections and labels cut to match).

    Args:
        segment: a segment of F frames.
        frames: how many frames to keep (all if >= F).

    Returns:
        The shortened segment.
    """
    if frames >= len(segment):
        return segment
    end = int(segment.timestamps_micros[frames])

    def cut(table: BoxTable) -> BoxTable:
        return table.take(np.flatnonzero(table.timestamps_micros < end))

    labels = None if segment.labels is None else cut(segment.labels)
    return Segment(segment.name, segment.timestamps_micros[:frames],
                   segment.world_from_vehicle[:frames], cut(segment.detections), labels)
