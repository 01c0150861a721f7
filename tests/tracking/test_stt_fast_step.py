"""The tracker's compiled per-frame helpers give the outputs of the numpy reference (issue 14).

The online tracker builds its features with compiled kernels
(:func:`sttrack.model.features.history_frame_features`, :func:`pair_frame_features`,
:func:`frame_free_rows`) instead of the numpy functions training uses (:func:`reference_yaw`,
:func:`write_frame_features`, :func:`frame_free_features`), converts states with
:func:`states_to_world_rows` and appends matched detections with one compiled pass
(``stt._append_detections``). Here the whole tracker runs a seeded segment twice, once with the
numpy versions swapped back in, and its written tables must agree row for row: the same ids,
and numbers within 1e-6 (on this platform they are bit-identical; the slack is for a libm whose
sin/cos/log round a float64 differently from numpy's, which may move a float32 feature by one
ulp). A planted bug in any kernel moves them by far more.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import sttrack.tracking.stt as stt
from sttrack.model import features as F
from sttrack.model.checkpoint import load_model
from sttrack.model.modules import ModelConfig, STTModel
from tests.model.feature_references import history_reference, pair_reference
from tests.training.synthetic import labelled_segment


def _append_reference(hist_rec, hist_static, hist_time, hist_valid, size, ti, di, rec, static,
                      t_now, alpha, grow):
    for arr, value in ((hist_rec, rec[di]), (hist_static, static[di]),
                       (hist_time, np.full(len(di), t_now)), (hist_valid, np.ones(len(di), bool))):
        arr[ti, 1:] = arr[ti, :-1]
        arr[ti, 0] = value
    a = np.full((len(ti), 3), alpha)
    if grow > 0.0:
        a[rec[di, 3:6] > size[ti]] = grow
    size[ti] = a * rec[di, 3:6] + (1.0 - a) * size[ti]


def _model() -> STTModel:
    path = stt.packaged_checkpoint_path()
    if path.is_file():
        return load_model(path)[0]
    torch.manual_seed(0)
    return STTModel(ModelConfig(appearance_dim=16)).eval()


def _run(model, segment) -> list:
    tracker = stt.STTTracker(model, stt.STTConfig())
    return [tracker.step(frame) for frame in segment.frames()]


@pytest.mark.parametrize(("objects", "fp", "seed"), [(40, 20.0, 11), (8, 2.0, 12)],
                         ids=["dense", "sparse"])
def test_step_outputs_equal_the_numpy_reference(objects, fp, seed, monkeypatch):
    model = _model()
    seg = labelled_segment(frames=30, objects=objects, seed=seed, fp_per_frame=fp,
                           feature_dim=model.config.appearance_dim, miss_rate=0.15)
    # Sizes that vary (so the size average takes both weights) and some absent detector motion.
    rng = np.random.default_rng(seed)
    seg.detections.boxes[:, 3:6] *= rng.uniform(0.8, 1.15, (len(seg.detections), 3))
    seg.detections.speed[rng.uniform(size=len(seg.detections)) < 0.1] = np.nan
    got = _run(model, seg)
    monkeypatch.setattr(stt, "history_frame_features", history_reference)
    monkeypatch.setattr(stt, "pair_frame_features", pair_reference)
    monkeypatch.setattr(stt, "frame_free_rows", F.frame_free_features)
    monkeypatch.setattr(stt, "states_to_world_rows", F.states_to_world)
    monkeypatch.setattr(stt, "_append_detections", _append_reference)
    want = _run(model, seg)
    rows = 0
    for g, w in zip(got, want, strict=True):
        assert list(g.object_ids) == list(w.object_ids)
        np.testing.assert_array_equal(g.types, w.types)
        for name in ("boxes", "speed", "accel", "scores"):
            np.testing.assert_allclose(getattr(g, name), getattr(w, name), rtol=0, atol=1e-6,
                                       err_msg=name)
        rows += len(g)
    assert rows > 30 * objects // 2  # the comparison saw tracks, not empty frames
