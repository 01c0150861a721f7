"""The tracker's fast inference path equals the network's training forward (issue 14).

:class:`sttrack.model.modules.STTInference` rearranges the training forward for speed (packed
pairs, written-out attention, a floor on the shifted attention scores before ``exp``). Here the
whole tracker runs once through it and once through a reference that calls the training forward
(:meth:`STTModel.track_queries`, :meth:`STTModel.decode_state`, :meth:`STTModel.interact` on padded
contexts): the written tables must agree row for row within float32 rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sttrack.model.checkpoint import load_model
from sttrack.model.features import feature_dim
from sttrack.model.modules import ModelConfig, STTModel, inference_module
from sttrack.tracking.stt import STTConfig, STTTracker, packaged_checkpoint_path
from tests.training.synthetic import labelled_segment


class _TrainingForward:
    """Stands in for ``STTTracker.inference``: the same calls through the training forward."""

    def __init__(self, model: STTModel) -> None:
        self.model = model

    def __call__(self, feats, valid, dt):
        q = self.model.track_queries(feats, valid, dt)
        return q, self.model.decode_state(q)

    def association_logits(self, queries, feats, track, slot, k):
        b = queries.shape[0]
        ctx = torch.zeros(b, k, feats.shape[1])
        ctx_valid = torch.zeros(b, k, dtype=torch.bool)
        ctx[track, slot] = feats
        ctx_valid[track, slot] = True
        logits, _ = self.model.interact(queries, ctx, ctx_valid)
        return logits[track, slot]


def _model() -> STTModel:
    path = packaged_checkpoint_path()
    if path.is_file():
        return load_model(path)[0]
    torch.manual_seed(0)
    return STTModel(ModelConfig(appearance_dim=16)).eval()


def _track(tracker: STTTracker, segment) -> list:
    tracker.reset()
    return [tracker.step(frame) for frame in segment.frames()]


@pytest.mark.parametrize("script", [True, False], ids=["torchscript", "eager"])
def test_tracker_outputs_equal_the_training_forward(script):
    model = _model()
    seg = labelled_segment(frames=25, objects=40, seed=5, fp_per_frame=20.0,
                           feature_dim=model.config.appearance_dim, miss_rate=0.1)
    fast = STTTracker(model, STTConfig(torchscript=script))
    reference = STTTracker(model, STTConfig())
    reference.inference = _TrainingForward(model)
    with torch.inference_mode():
        got, want = _track(fast, seg), _track(reference, seg)
    rows = 0
    for g, w in zip(got, want, strict=True):
        assert list(g.object_ids) == list(w.object_ids)
        np.testing.assert_array_equal(g.types, w.types)
        np.testing.assert_allclose(g.boxes, w.boxes, rtol=0, atol=1e-4)
        np.testing.assert_allclose(g.speed, w.speed, rtol=0, atol=1e-4)
        np.testing.assert_allclose(g.accel, w.accel, rtol=0, atol=1e-4)
        np.testing.assert_allclose(g.scores, w.scores, rtol=0, atol=1e-5)
        rows += len(g)
    assert rows > 25 * 20  # the comparison saw the tracks, not empty frames


@pytest.mark.parametrize("script", [True, False], ids=["torchscript", "eager"])
def test_attention_far_below_its_max_is_still_exact(script):
    """Scores hundreds apart: the floor before ``exp`` must not give such keys visible weight."""
    cfg = ModelConfig(d_model=32, heads=4, ff_dim=64, track_length=6, context_size=5,
                      appearance_dim=0)
    torch.manual_seed(1)
    model = STTModel(cfg).eval()
    with torch.no_grad():  # large q and k projections: score gaps of hundreds within a set
        for layer in [*model.fusion.layers, *model.interaction.layers]:
            layer.self_attn.in_proj_weight[: 2 * cfg.d_model] *= 30.0
        model.pool.attn.in_proj_weight[: 2 * cfg.d_model] *= 30.0
    inference = inference_module(model, script=script)
    g = torch.Generator().manual_seed(2)
    b, c = 6, feature_dim(0)
    hist = torch.randn(b, 6, c, generator=g) * 3.0
    ctx = torch.randn(b, 5, c, generator=g) * 3.0
    hist_valid = torch.arange(6)[None] < torch.tensor([6, 5, 3, 1, 6, 2])[:, None]
    ctx_valid = torch.arange(5)[None] < torch.tensor([5, 4, 2, 1, 3, 5])[:, None]
    dt = -0.1 * torch.arange(6, dtype=torch.float32).expand(b, 6)
    with torch.no_grad():
        queries = model.track_queries(hist, hist_valid, dt)
        logits, _ = model.interact(queries, ctx, ctx_valid)
        q, state = inference(hist, hist_valid, dt)
        track, slot = ctx_valid.nonzero(as_tuple=True)
        packed = inference.association_logits(q, ctx[track, slot], track, slot, 5)
        # The case exists: some valid key's score is > 80 below its set's max.
        layer = model.fusion.layers[0]
        x = layer.norm1(torch.cat([model.agg_token.expand(b, 1, -1),
                                   model.encode_detections(hist) + model._time_encoding(dt)], 1))
        qkv = torch.nn.functional.linear(x, layer.self_attn.in_proj_weight,
                                         layer.self_attn.in_proj_bias)
        qh = qkv[..., : cfg.d_model].reshape(b, 7, 4, 8).transpose(1, 2)
        kh = qkv[..., cfg.d_model: 2 * cfg.d_model].reshape(b, 7, 4, 8).transpose(1, 2)
        s = (qh @ kh.transpose(-1, -2)) / 8 ** 0.5
        full = hist_valid[0].all()
        assert full and (s[0].amax(-1) - s[0].amin(-1)).max() > 200.0
    torch.testing.assert_close(q, queries, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(state, model.decode_state(queries), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(packed, logits[track, slot], rtol=1e-5, atol=1e-5)
