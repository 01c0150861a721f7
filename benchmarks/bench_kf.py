"""KF tracker step() latency with ~100 tracks and ~150 detections per frame.

Prints p50 / p99 of ``KalmanTracker.step`` and of a naive per-track baseline measured in the same
run (AB3DMOT-style: one 6-state filter object per track, a Python loop over tracks for predict and
update, all-pairs 3D GIoU from ``sttrack.geometry.iou``), and their ratio.

    .venv/bin/python benchmarks/bench_kf.py [--frames 200] [--objects 110] [--clutter 130] [--config F]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from sttrack.geometry.iou import giou_3d  # noqa: E402
from sttrack.tracking.base import detections_in_world  # noqa: E402
from sttrack.tracking.kalman import KalmanTracker, MotionModel, linear_transition  # noqa: E402
from tracking.synth import segment_from_world, trajectory  # noqa: E402


def scene(frames: int, objects: int, clutter: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    trajs, types = [], []
    for i in range(objects):
        ped = i % 4 == 0
        v = rng.uniform(-1.5, 1.5, 2) if ped else rng.uniform(-12, 12, 2) * (rng.random() < 0.5)
        size = (0.8, 0.8, 1.8) if ped else (4.5, 2.0, 1.6)
        trajs.append(trajectory(frames, *rng.uniform(-70, 70, 2), *v, size=size))
        types.append(2 if ped else 1)
    ghosts = [trajectory(frames, *rng.uniform(-70, 70, 2), 0.0, 0.0) for _ in range(clutter)]
    boxes = np.stack(trajs + ghosts, 1)
    present = np.ones(boxes.shape[:2], bool)
    present[:, objects:] = rng.random((frames, clutter)) < 0.3  # flickering ghosts
    present[:, :objects] &= rng.random((frames, objects)) < 0.95
    # ghosts move each frame (clutter), objects are noisy
    boxes[:, objects:, :2] += rng.normal(scale=3.0, size=(frames, clutter, 2))
    scores = rng.uniform(0.2, 1.0, boxes.shape[:2])
    return segment_from_world(boxes, np.array(types + [1] * clutter, np.int8), noise_m=0.15,
                              present=present, scores=scores, ego_speed=10.0, seed=seed)


class NaiveKF:
    """Per-track Python-loop KF (the baseline): same CA model, GIoU association."""

    def __init__(self):
        self.tracks: list[dict] = []
        self.last = None

    def step(self, frame):
        det = detections_in_world(frame)
        if self.last is not None:
            f, q = linear_transition((frame.timestamp_micros - self.last) * 1e-6, _CA)
            for t in self.tracks:
                t["x"] = f @ t["x"]
                t["p"] = f @ t["p"] @ f.T + q
        self.last = frame.timestamp_micros
        boxes = np.array([np.r_[t["x"][:2], t["box"][2:]] for t in self.tracks]).reshape(-1, 7)
        g = giou_3d(boxes, det.boxes) if len(boxes) and len(det) else np.zeros((len(boxes), len(det)))
        cost = np.where(g > -0.5, 1 - g, 1e6)
        r, c = linear_sum_assignment(cost)
        used = set()
        h = np.eye(2, 6)
        for i, j in zip(r, c, strict=True):
            if cost[i, j] >= 1e6:
                continue
            t = self.tracks[i]
            s = h @ t["p"] @ h.T + 0.09 * np.eye(2)
            k = t["p"] @ h.T @ np.linalg.inv(s)
            t["x"] = t["x"] + k @ (det.boxes[j, :2] - h @ t["x"])
            t["p"] = (np.eye(6) - k @ h) @ t["p"]
            t["box"] = det.boxes[j]
            used.add(j)
        for j in range(len(det)):
            if j not in used and det.scores[j] > 0.5:
                self.tracks.append({"x": np.r_[det.boxes[j, :2], np.zeros(4)],
                                    "p": np.diag([0.09, 0.09, 100, 100, 9, 9]), "box": det.boxes[j]})
        self.tracks = self.tracks[-100:]


_CA = MotionModel.CA


def timed(tracker, seg, warmup: int) -> np.ndarray:
    ms = []
    for i, frame in enumerate(seg.frames()):
        t0 = time.perf_counter()
        tracker.step(frame)
        if i >= warmup:
            ms.append((time.perf_counter() - t0) * 1e3)
    return np.array(ms)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--objects", type=int, default=110)
    ap.add_argument("--clutter", type=int, default=130)
    ap.add_argument("--config", type=Path, default=None, help="KF config (default: shipped)")
    args = ap.parse_args()
    seg = scene(args.frames, args.objects, args.clutter)
    kf = KalmanTracker.build(args.config)
    print(f"kf config: {args.config or 'shipped'} (motion model {kf.config.motion_model.value}, "
          f"association {kf.config.association.value})")
    timed(kf, scene(20, 10, 5), 0)  # compile numba kernels outside the measurement
    kf.reset()
    kf_ms = timed(kf, seg, warmup=20)
    n_tracks = len(kf.life)
    naive_ms = timed(NaiveKF(), seg, warmup=20)
    dets = len(seg.detections) / len(seg)
    print(f"frames {len(kf_ms)} measured, {dets:.0f} detections/frame, {n_tracks} live tracks at end")
    for name, ms in (("kf (batched)", kf_ms), ("naive per-track loop", naive_ms)):
        print(f"{name:22s} p50 {np.percentile(ms, 50):7.3f} ms   p99 {np.percentile(ms, 99):7.3f} ms")
    print(f"speed-up p50: {np.percentile(naive_ms, 50) / np.percentile(kf_ms, 50):.1f}x")


if __name__ == "__main__":
    main()
