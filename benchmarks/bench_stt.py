"""Latency of the online STT tracker's ``step()`` (p50 / p99 ms per frame) on this machine.

    .venv/bin/python benchmarks/bench_stt.py [--checkpoint FILE] [--threads 1] [--frames 100]

A synthetic scene (tests/training/synthetic.py) with 100 objects and ~50 false positives per frame
gives ~150 detections and ~100 live tracks per frame, the issue's operating point. Reports the
mean number of live tracks and detections next to the timings, and the KF tracker's timings on
the same frames as the baseline (each tracker runs the segment once to warm up — numba and
TorchScript compile on first use — then once timed). STT runs twice: with its inference path
in TorchScript (the default) and in eager mode (``torchscript = false``). Without a checkpoint
(and none shipped) a randomly initialised model of the default size is used: the cost of a step
does not depend on the weights, only on the number of tracks and detections.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.training.synthetic import labelled_segment  # noqa: E402

from sttrack.model.checkpoint import load_model  # noqa: E402
from sttrack.model.modules import ModelConfig, STTModel  # noqa: E402
from sttrack.tracking.base import build_tracker  # noqa: E402
from sttrack.tracking.stt import STTConfig, STTTracker, packaged_checkpoint_path  # noqa: E402


def run(tracker, segment) -> tuple[np.ndarray, float]:
    tracker.reset()
    ms, live = [], []
    for frame in segment.frames():
        t0 = time.perf_counter()
        tracker.step(frame)
        ms.append((time.perf_counter() - t0) * 1e3)
        live.append(len(tracker.life))
    return np.array(ms), float(np.mean(live))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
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
    n_det = len(seg.detections) / len(seg)
    print(f"model: {source}; {args.threads} thread(s); {n_det:.0f} detections/frame")
    print("| tracker | live tracks (mean) | p50 ms | p99 ms | p50 / KF p50 |")
    print("|---|---|---|---|---|")
    kf = build_tracker("kf")
    run(kf, seg)  # warm-up
    ms, live = run(kf, seg)
    kf_p50 = np.percentile(ms, 50)
    print(f"| kf (baseline) | {live:.0f} | {kf_p50:.2f} | {np.percentile(ms, 99):.2f} | 1.0 |")
    for label, script in (("stt", True), ("stt, eager (torchscript = false)", False)):
        stt = STTTracker(model, STTConfig(threads=args.threads, torchscript=script))
        run(stt, seg)  # warm-up
        ms, live = run(stt, seg)
        p50 = np.percentile(ms, 50)
        print(f"| {label} | {live:.0f} | {p50:.2f} | {np.percentile(ms, 99):.2f} | "
              f"{p50 / kf_p50:.1f} |")

if __name__ == "__main__":
    main()
