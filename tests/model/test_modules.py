import pytest
import torch

from sttrack.errors import InputError
from sttrack.model.features import feature_dim
from sttrack.model.modules import ModelConfig, STTModel, inference_module

CFG = ModelConfig(d_model=32, heads=4, ff_dim=64, track_length=5, context_size=6, appearance_dim=3)


def _inputs(b=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = feature_dim(3)
    hist = torch.randn(b, 5, c, generator=g)
    ctx = torch.randn(b, 6, c, generator=g)
    hist_valid = torch.tensor([[1, 1, 1, 1, 1], [1, 1, 0, 0, 0], [1, 0, 0, 0, 0], [1, 1, 1, 0, 0]],
                              dtype=torch.bool)[:b]
    ctx_valid = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0],
                              [1, 1, 0, 0, 0, 0]], dtype=torch.bool)[:b]
    dt = -0.1 * torch.arange(5, dtype=torch.float32).expand(b, 5)
    return hist, hist_valid, dt, ctx, ctx_valid


def test_shapes():
    model = STTModel(CFG).eval()
    out = model(*_inputs())
    assert out["logits"].shape == (4, 6)
    assert out["state_t"].shape == (4, 6) and out["state_prev"].shape == (4, 6)
    assert model.track_queries(*_inputs()[:3]).shape == (4, 32)
    assert torch.isfinite(out["state_t"]).all() and torch.isfinite(out["state_prev"]).all()


def test_padding_never_leaks():
    torch.manual_seed(0)
    model = STTModel(CFG).eval()
    hist, hv, dt, ctx, cv = _inputs()
    with torch.no_grad():
        a = model(hist, hv, dt, ctx, cv)
        hist2, ctx2, dt2 = hist.clone(), ctx.clone(), dt.clone()
        hist2[~hv] = 1e3 * torch.randn_like(hist2[~hv])
        dt2[~hv] = 55.0
        ctx2[~cv] = -1e3
        b = model(hist2, hv, dt2, ctx2, cv)
    torch.testing.assert_close(a["state_t"], b["state_t"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(a["state_prev"], b["state_prev"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(a["logits"][cv], b["logits"][cv], rtol=1e-5, atol=1e-5)
    assert torch.isneginf(a["logits"][~cv]).all()


def test_valid_slots_do_matter():
    torch.manual_seed(0)
    model = STTModel(CFG).eval()
    hist, hv, dt, ctx, cv = _inputs()
    with torch.no_grad():
        a = model(hist, hv, dt, ctx, cv)
        hist2 = hist.clone()
        hist2[0, 0] += 1.0
        b = model(hist2, hv, dt, ctx, cv)
    assert not torch.allclose(a["state_prev"][0], b["state_prev"][0])
    torch.testing.assert_close(a["state_prev"][1:], b["state_prev"][1:])


def test_batch_independence():
    torch.manual_seed(0)
    model = STTModel(CFG).eval()
    inputs = _inputs()
    with torch.no_grad():
        full = model(*inputs)
        one = model(*[x[1:2] for x in inputs])
    torch.testing.assert_close(full["state_t"][1:2], one["state_t"], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kw", [{"d_model": 30, "heads": 4}, {"tf_layers": 0}, {"context_size": 0}],
                         ids=["width not divisible by heads", "no TF layer", "no context"])
def test_bad_config(kw):
    with pytest.raises(InputError):
        ModelConfig.from_dict(kw)


def test_detach_queries_freezes_everything_but_heads():
    model = STTModel(CFG)
    out = model(*_inputs(), detach_queries=True)
    (out["state_t"].sum() + out["state_prev"].sum()).backward()
    heads = {id(p) for p in model.state_head_parameters()}
    for p in model.parameters():
        assert (p.grad is not None) == (id(p) in heads)


# -- the tracker's inference path (STTInference) ------------------------------------------------


def _packed(ctx, ctx_valid, order=None):
    """The valid context slots of (B, K, C) inputs as packed pairs (features, track, slot)."""
    rows, cols = ctx_valid.nonzero(as_tuple=True)
    if order is not None:
        rows, cols = rows[order], cols[order]
    return ctx[rows, cols], rows, cols


@pytest.mark.parametrize("script", [False, True], ids=["eager", "torchscript"])
@pytest.mark.parametrize(
    "kw",
    [{}, {"tf_layers": 1}, {"tf_layers": 3, "tdi_layers": 2}, {"heads": 1}],
    ids=["default layers", "no fusion layer", "deeper", "one head"],
)
def test_inference_path_equals_training_forward(kw, script):
    torch.manual_seed(0)
    model = STTModel(CFG.replace(**kw)).eval()
    inference = inference_module(model, script=script)
    hist, hv, dt, ctx, cv = _inputs()
    with torch.inference_mode():
        queries = model.track_queries(hist, hv, dt)
        logits, _ = model.interact(queries, ctx, cv)
        states = model.decode_state(queries)
        q, state = inference(hist, hv, dt)
        packed = inference.association_logits(q, *_packed(ctx, cv), cv.shape[1])
    torch.testing.assert_close(q, queries, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(state, states, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(packed, logits[cv], rtol=1e-5, atol=1e-5)


def test_inference_pairs_in_any_order_and_padding_unseen():
    torch.manual_seed(0)
    model = STTModel(CFG).eval()
    inference = inference_module(model, script=False)
    hist, hv, dt, ctx, cv = _inputs()
    q = torch.randn(4, CFG.d_model)
    with torch.inference_mode():
        a = inference.association_logits(q, *_packed(ctx, cv), 6)
        order = torch.randperm(int(cv.sum()), generator=torch.Generator().manual_seed(1))
        b = inference.association_logits(q, *_packed(ctx, cv, order), 6)
        wider = inference.association_logits(q, *_packed(ctx, cv), 9)  # K above the largest slot
        hist2 = hist.clone()
        hist2[~hv] = 1e3
        q1, s1 = inference(hist, hv, dt)
        q2, s2 = inference(hist2, hv, dt)
    torch.testing.assert_close(b, a[order], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(wider, a, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(q2, q1, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(s2, s1, rtol=1e-5, atol=1e-5)


def test_inference_uses_the_current_parameters():
    torch.manual_seed(0)
    model = STTModel(CFG).eval()
    inference = inference_module(model, script=True)
    hist, hv, dt, ctx, cv = _inputs()
    with torch.inference_mode():
        before, _ = inference(hist, hv, dt)
    with torch.no_grad():
        model.query_norm.bias.add_(1.0)
    with torch.inference_mode():
        after, _ = inference(hist, hv, dt)
        torch.testing.assert_close(after, model.track_queries(hist, hv, dt), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(after, before + 1.0, rtol=1e-5, atol=1e-5)


def test_inference_module_is_scripted_unless_asked_not_to():
    model = STTModel(CFG).eval()
    assert isinstance(inference_module(model), torch.jit.ScriptModule)
    assert not isinstance(inference_module(model, script=False), torch.jit.ScriptModule)


def test_inference_module_falls_back_to_eager_without_source(monkeypatch):
    def no_source(module):
        raise OSError("could not get source code")

    monkeypatch.setattr(torch.jit, "script", no_source)
    with pytest.warns(RuntimeWarning, match="eager mode"):
        module = inference_module(STTModel(CFG).eval())
    assert not isinstance(module, torch.jit.ScriptModule)
