"""Tuning the ``kf`` tracker on a labelled training split by coordinate descent.

The objective is the mean over the evaluated classes (those with ground truth) of
``(MOTA + S-MOTA) / 2`` at LEVEL_2 (each metric at its own best score cutoff, DESIGN §5), so a
setting that buys MOTA by ruining the states (or the reverse) does not win.

Search: the parameters of :data:`SEARCH_SPACE` are visited in order, each over its candidate
values with all others held at their current best; a candidate is kept only if it improves the
objective by more than ``min_gain``. ``rounds`` passes are made (a pass without any improvement
stops early). Segments are read once and tracked in memory; per-class parameters only change
their class's tracks, so the search is exact coordinate descent over a discrete grid.
Everything is deterministic: same data, same space, same result.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sttrack.data.io import Segment
from sttrack.errors import InputError
from sttrack.tracking.base import track_segment
from sttrack.tracking.kalman import KalmanConfig, KalmanTracker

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


def score_config(config: KalmanConfig, segments: Sequence[Segment], level: int = 2
                 ) -> tuple[float, dict[str, dict[str, float]]]:
    """Tracks the segments with a config and evaluates MOTA and S-MOTA.

    Args:
        config: the KF config.
        segments: labelled segments.
        level: difficulty level.

    Returns:
        The objective and per-class ``{"mota", "s_mota"}``.
    """
    from sttrack.metrics.evaluate import evaluate

    tracker = KalmanTracker(config)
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
    start: KalmanConfig,
    segments: Sequence[Segment],
    *,
    rounds: int = 2,
    keys: Sequence[str] | None = None,
    min_gain: float = 1e-4,
    level: int = 2,
    progress: Callable[[Trial, float], None] | None = None,
) -> tuple[KalmanConfig, list[Trial]]:
    """Coordinate descent over :data:`SEARCH_SPACE` (see the module docstring).

    Args:
        start: the initial config.
        segments: labelled training segments.
        rounds: passes over the parameters.
        keys: restrict the search to these dotted keys (default: all).
        min_gain: improvement needed to move.
        level: difficulty level of the evaluation.
        progress: called after each trial with the trial and the elapsed seconds.

    Returns:
        The best config and every trial, in order.
    """
    space = [(k, c) for k, c in SEARCH_SPACE if keys is None or k in keys]
    unknown = sorted(set(keys or ()) - {k for k, _ in SEARCH_SPACE})
    if unknown:
        raise InputError(f"unknown tuning key(s) {', '.join(unknown)}; known: "
                         f"{', '.join(k for k, _ in SEARCH_SPACE)}")
    if any(seg.labels is None for seg in segments):
        raise InputError("tuning needs labelled segments (the dataset has no labels/)")
    t0 = time.perf_counter()
    best = start.to_dict()
    best_obj, metrics = score_config(start, segments, level)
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
                    cfg = KalmanConfig.from_dict(trial_dict, where="tuning")
                except InputError:
                    continue  # an inconsistent combination (e.g. low_score > high_score)
                obj, metrics = score_config(cfg, segments, level)
                kept = obj > best_obj + min_gain
                trials.append(Trial(key, value, obj, metrics, kept))
                if progress:
                    progress(trials[-1], time.perf_counter() - t0)
                if kept:
                    best, best_obj, current, improved = trial_dict, obj, value, True
        if not improved:
            break
    return KalmanConfig.from_dict(best, where="tuning"), trials
