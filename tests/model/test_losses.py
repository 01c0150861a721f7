import math

import pytest
import torch

from sttrack.model.losses import LossConfig, stt_loss


def _case():
    logits = torch.tensor([[0.0, 2.0, float("-inf")], [1.0, float("-inf"), float("-inf")]])
    valid = torch.tensor([[True, True, False], [True, False, False]])
    label = torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    state_t = torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 6])
    target_t = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, float("nan")]])
    state_prev = torch.tensor([[0.0] * 6, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    target_prev = torch.tensor([[float("nan")] * 6, [0.0] * 6])
    out = {"logits": logits, "state_t": state_t, "state_prev": state_prev}
    return out, label, valid, target_t, target_prev


def test_hand_computed():
    out, label, valid, target_t, target_prev = _case()
    total, parts = stt_loss(out, label, valid, target_t, target_prev, LossConfig())
    bce = (math.log(2) + math.log(1 + math.exp(-2.0)) + math.log(1 + math.exp(1.0))) / 2
    l_t = (1.0 + 1.0 + 10 * 0.5) / 2  # position 1, velocity 1, acceleration 10 x 0.5; NaN ignored
    l_prev = 2.0 / 2  # first sample has no box at t-1
    assert parts["assoc"].item() == pytest.approx(bce, rel=1e-6)
    assert parts["state_t"].item() == pytest.approx(l_t)
    assert parts["state_prev"].item() == pytest.approx(l_prev)
    assert total.item() == pytest.approx(10 * bce + l_t + l_prev, rel=1e-6)


@pytest.mark.parametrize("terms,expected", [("assoc", "a"), ("state", "s")], ids=["assoc only", "state only"])
def test_terms(terms, expected):
    out, label, valid, target_t, target_prev = _case()
    total, parts = stt_loss(out, label, valid, target_t, target_prev, LossConfig(), terms=terms)
    want = 10 * parts["assoc"] if expected == "a" else parts["state_t"] + parts["state_prev"]
    assert total.item() == pytest.approx(want.item(), rel=1e-6)


def test_gradients_finite_with_padding_and_nan_targets():
    out, label, valid, target_t, target_prev = _case()
    out = {k: v.clone().requires_grad_(True) for k, v in out.items()}
    total, _ = stt_loss(out, label, valid, target_t, target_prev, LossConfig())
    total.backward()
    for v in out.values():
        assert torch.isfinite(v.grad).all()
    assert (out["logits"].grad[~valid] == 0).all()
