"""Latency of the online STT tracker's ``step()`` (p50 / p99 ms per frame) on this machine.

    .venv/bin/python benchmarks/bench_stt.py [--checkpoint FILE] [--threads 1] [--frames 100]
        [--repeat 3] [--profile] [--src DIR] [--eager]

A synthetic scene (tests/training/synthetic.py) with 100 objects and ~50 false positives per frame
gives ~150 detections and ~100 live tracks per frame, the issue's operating point. Reports the
mean number of live tracks and detections next to the timings, and the KF tracker's timings on
the same frames as the baseline (each tracker runs the segment once to warm up — numba and
TorchScript compile on first use — then ``--repeat`` times timed, KF and STT alternating so that
both see the same machine load). Each step is timed in wall time (``perf_counter``) and in the
thread's CPU time (``thread_time``): on a shared machine the wall time holds other processes'
time slices, the CPU time does not. ``--eager`` adds a run with ``torchscript = false``.

``--profile`` adds the per-phase CPU time of one STT step (the issue's breakdown): the tracker's
helper functions are wrapped with timers (feature building, context search, network, assignment,
life cycle, output); what is left of ``step()`` is "glue". ``--src DIR`` imports ``sttrack`` from
another source tree (e.g. ``git archive COMMIT src | tar -x -C /tmp/old``, then ``--src
/tmp/old/src``) to measure the code before a change under the same load.

Without a checkpoint (and none shipped) a randomly initialised model of the default size is used:
the cost of a step does not depend on the weights, only on the number of tracks and detections.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# Functions of sttrack.tracking.stt wrapped by --profile, by phase (names absent in a tree are
# skipped, so that older and newer trees profile alike).
PHASES: dict[str, tuple[str, ...]] = {
    "features": ("detections_in_world", "world_records", "frame_free_features",
                 "frame_free_rows", "write_frame_features", "reference_yaw",
                 "history_frame_features", "pair_frame_features"),
    "context search": ("_context_pairs",),
    "assignment": ("assign_pairs",),
    "life cycle": ("_append_detections",),
    "output": ("states_to_world", "states_to_world_rows", "tracks_table"),
}
METHODS: dict[str, tuple[str, ...]] = {
    "assignment": ("_births",),
    "life cycle": ("_keep", "_append", "_add_tracks"),
    "output": ("_smooth_positions", "_boxes"),
}
LIFECYCLE_METHODS = ("update", "compact", "birth", "output_mask", "id_strings", "birth_mask")


class _Clock:
    """Accumulates the CPU time of wrapped calls per phase (outermost call only)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = defaultdict(float)
        self.depth = 0

    def wrap(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth:
                return fn(*args, **kwargs)
            self.depth += 1
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.ms[phase] += (time.thread_time() - t0) * 1e3
                self.depth -= 1
        return timed


class _TimedNetwork:
    """Stands in for ``STTTracker.inference`` and times its two entry points as "network"."""

    def __init__(self, inner: Any, clock: _Clock) -> None:
        self._inner = inner
        self._call = clock.wrap("network", inner.__call__)
        self.association_logits = clock.wrap("network", inner.association_logits)

    def __call__(self, *args: Any) -> Any:
        return self._call(*args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def instrument(stt_module: Any, tracker: Any) -> _Clock:
    """Wraps the tracker's helpers (module functions and its own methods) with phase timers."""
    clock = _Clock()
    for phase, names in PHASES.items():
        for name in names:
            if hasattr(stt_module, name):
                setattr(stt_module, name, clock.wrap(phase, getattr(stt_module, name)))
    for phase, names in METHODS.items():
        for name in names:
            if hasattr(tracker, name):
                setattr(tracker, name, clock.wrap(phase, getattr(tracker, name)))
    for name in LIFECYCLE_METHODS:
        setattr(tracker.life, name, clock.wrap("life cycle", getattr(tracker.life, name)))
    tracker.inference = _TimedNetwork(tracker.inference, clock)
    return clock


def run(tracker: Any, frames: list[Any]) -> tuple[np.ndarray, np.ndarray, float]:
    """(F,) wall ms, (F,) CPU ms per step and the mean number of live tracks."""
    tracker.reset()
    wall, cpu, live = [], [], []
    for frame in frames:
        t0, c0 = time.perf_counter(), time.thread_time()
        tracker.step(frame)
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
        live.append(len(tracker.life))
    return np.array(wall), np.array(cpu), float(np.mean(live))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--eager", action="store_true")
    ap.add_argument("--src", type=Path, default=None,
                    help="import sttrack from this source folder instead of the installed one")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    if args.src is not None:
        sys.path.insert(0, str(args.src.resolve()))

    import torch
    from tests.training.synthetic import labelled_segment

    import sttrack.tracking.stt as stt_module
    from sttrack.model.checkpoint import load_model
    from sttrack.model.modules import ModelConfig, STTModel
    from sttrack.tracking.base import build_tracker
    from sttrack.tracking.stt import STTConfig, STTTracker, packaged_checkpoint_path

    path = args.checkpoint or packaged_checkpoint_path()
    if path.is_file():
        model, _ = load_model(path)
        source = str(path)
    else:
        torch.manual_seed(0)
        model = STTModel(ModelConfig(appearance_dim=16)).eval()
        source = "random init (no checkpoint)"
    seg = labelled_segment(frames=args.frames, objects=100, seed=3, fp_per_frame=50.0,
                           feature_dim=model.config.appearance_dim, miss_rate=0.05)
    frames = list(seg.frames())
    n_det = len(seg.detections) / len(seg)
    print(f"sttrack from {Path(stt_module.__file__).parents[2]}; model: {source}; "
          f"{args.threads} thread(s); {n_det:.0f} detections/frame; {args.frames} frames x "
          f"{args.repeat} runs")
    trackers: list[tuple[str, Any]] = [("kf (baseline)", build_tracker("kf")),
                                       ("stt", STTTracker(model, STTConfig(threads=args.threads)))]
    if args.eager:
        trackers.append(("stt, eager (torchscript = false)",
                         STTTracker(model, STTConfig(threads=args.threads, torchscript=False))))
    for _, tracker in trackers:
        run(tracker, frames)  # warm-up: numba, TorchScript
    results: dict[str, list[tuple[np.ndarray, np.ndarray, float]]] = defaultdict(list)
    for _ in range(args.repeat):
        for label, tracker in trackers:
            results[label].append(run(tracker, frames))
    print("| tracker | live tracks (mean) | wall p50 ms | wall p99 ms | CPU p50 ms | CPU p99 ms "
          "| CPU p50 / KF CPU p50 |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    kf_cpu = float(np.median([np.percentile(c, 50) for _, c, _ in results["kf (baseline)"]]))
    for label, runs in results.items():
        def med(q: float, i: int, runs: list[Any] = runs) -> float:
            return float(np.median([np.percentile(r[i], q) for r in runs]))
        print(f"| {label} | {runs[0][2]:.0f} | {med(50, 0):.2f} | {med(99, 0):.2f} | "
              f"{med(50, 1):.2f} | {med(99, 1):.2f} | {med(50, 1) / kf_cpu:.1f} |")
    print("(medians over the runs of each run's percentile)")
    if args.profile:
        tracker = STTTracker(model, STTConfig(threads=args.threads))
        clock = instrument(stt_module, tracker)
        run(tracker, frames)
        clock.ms.clear()
        total = 0.0
        for _ in range(args.repeat):
            _, cpu, _ = run(tracker, frames)
            total += float(cpu.sum())
        steps = args.repeat * len(frames)
        print("\n| phase of step() | CPU ms per frame | share |")
        print("|---|---:|---:|")
        rest = total
        for phase in ("features", "context search", "network", "assignment", "life cycle",
                      "output"):
            ms = clock.ms.get(phase, 0.0)
            rest -= ms
            print(f"| {phase} | {ms / steps:.3f} | {ms / total:.0%} |")
        print(f"| glue (rest of step) | {rest / steps:.3f} | {rest / total:.0%} |")
        print(f"| **total (instrumented)** | **{total / steps:.3f}** | |")


if __name__ == "__main__":
    main()
