"""The compiled kernels never index out of bounds (numba does not check bounds by default).

numba reads and writes past an array's end without complaint unless ``NUMBA_BOUNDSCHECK=1``, so
an off-by-one in a kernel (a loop to 5 over a box's 4 corners, a scratch view sliced too short)
can leave the results intact on the inputs the tests use while reading or corrupting memory on
others. This test runs the tracking and evaluation pipeline once in a subprocess compiled with
bounds checking: the IoU kernels, an assignment that is dense throughout, the KF tracker
(Kalman filter, sparse GIoU association, assignment; the shipped CTRA model and the CA and CV
ones, one with the Mahalanobis gate), the STT tracker with the shipped
checkpoint (the compiled feature kernels) and the evaluator (matching, CLEAR counts, identity
metrics). Any out-of-bounds index raises ``IndexError`` there. The mutation run (``make mutate``)
finds such off-by-ones as mutants that every value-checking test lets through.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WORKLOAD = r'''
import numpy as np
from numba import config
assert config.BOUNDSCHECK, "NUMBA_BOUNDSCHECK is not on"
from sttrack.geometry.iou import bev_giou, bev_iou, giou_3d, iou_3d
from sttrack.metrics.evaluate import evaluate
from sttrack.tracking.base import build_tracker, track_segment
from sttrack.tracking.stt import STTTracker, packaged_checkpoint_path
from tests.training.synthetic import labelled_segment

rng = np.random.default_rng(0)
a = np.column_stack([rng.normal(0, 2, (24, 3)), rng.uniform(0.3, 5, (24, 3)), rng.uniform(-4, 4, 24)])
b = a[rng.permutation(24)] + rng.normal(0, 0.4, (24, 7)) * [1, 1, 1, 0, 0, 0, 1]
b[:4] = a[:4]                                    # identical boxes
b[4:8] = a[4:8] * [1, 1, 1, 0.5, 0.5, 0.5, 1]    # nested
for f in (bev_iou, iou_3d, bev_giou, giou_3d):
    assert np.isfinite(f(a, b)).all()
# an assignment whose every track and detection is in the dense sub-problem (no single pairs)
from sttrack.tracking.association import assign_pairs
ii, jj = (x.ravel().astype(np.int64) for x in np.indices((5, 6)))
ti, di = assign_pairs((ii, jj, rng.uniform(0.0, 1.0, 30)), np.ones(5, np.int8),
                      np.ones(6, np.int8), np.full(5, 2.0), np.ones(5, bool), np.ones(6, bool))
assert len(ti) == 5 and len(set(di.tolist())) == 5
seg = labelled_segment(frames=25, objects=12, seed=1, fp_per_frame=3.0, feature_dim=0)
tracks = {}
stt = STTTracker.build(checkpoint=packaged_checkpoint_path())
# the shipped KF is CTRA with GIoU; the CA / CV kernels (per-axis predict and update, heading
# alignment to the velocity) and the Mahalanobis gate run only in these two
from sttrack.tracking.kalman import AssociationMetric, KalmanConfig, KalmanTracker, MotionModel
ca = KalmanTracker(KalmanConfig(motion_model=MotionModel.CA))
cv = KalmanTracker(KalmanConfig(motion_model=MotionModel.CV,
                                association=AssociationMetric.MAHALANOBIS))
for name, tracker in (("kf", build_tracker("kf")), ("kf-ca", ca), ("kf-cv-mahalanobis", cv),
                      ("stt", stt)):
    tracks[name] = track_segment(tracker, seg)[0]
    assert len(tracks[name]) > 0, name
for name, t in tracks.items():
    result = evaluate({seg.name: seg.labels}, {seg.name: t}, level=2)
    assert result is not None
print("bounds ok")
'''


def test_pipeline_runs_with_bounds_checking(tmp_path: Path) -> None:
    # a cache of its own (bounds-checked code must not mix with the normal cache); the mutation
    # runner passes one warmed by the unmutated tree, minus the mutated module's entries
    cache = os.environ.get("STTRACK_BOUNDSCHECK_CACHE") or str(tmp_path / "numba")
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": cache,
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    # cwd: the tree, so that mutation/run.py finds (and stops) it by its working folder
    run = subprocess.run([sys.executable, "-c", WORKLOAD], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=540, check=False)
    assert run.returncode == 0 and "bounds ok" in run.stdout, run.stderr[-3000:]
