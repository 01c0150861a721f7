"""The STT training loss (paper §III-C, DESIGN §7).

For each sample (a track at time t with its K context detections)::

    L = gamma * sum_k BCE(AS_k, y_k)  +  lambda * |S_t - S*_t|_w  +  alpha * |S_{t-1} - S*_{t-1}|_w

where the BCE runs over the valid context slots only, ``|.|_w`` is the L1 norm with per-state
weights (position, velocity, acceleration: 1, 1, 10 by default) over the target components that
are known (NaN targets, e.g. labels without speed, and samples without a gt box at t-1 are left
out), and the batch loss is the mean over samples. Dividing by the batch size (not by the number of
valid terms) keeps the loss a plain mean over samples, so that data-parallel shards of equal size
average to exactly the single-process loss.
"""

from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F

from sttrack.types import FrozenConfig


@dataclasses.dataclass(frozen=True)
class LossConfig(FrozenConfig):
    """Loss weights.

    Attributes:
        assoc_weight: gamma, weight of the association BCE.
        state_t_weight: lambda, weight of the L1 on the TDI state at t.
        state_prev_weight: alpha, weight of the L1 on the TSD state at t-1.
        position_weight: per-state weight of position.
        velocity_weight: per-state weight of velocity.
        acceleration_weight: per-state weight of acceleration.
    """

    assoc_weight: float = 10.0
    state_t_weight: float = 1.0
    state_prev_weight: float = 1.0
    position_weight: float = 1.0
    velocity_weight: float = 1.0
    acceleration_weight: float = 10.0

    def state_weights(self) -> torch.Tensor:
        """(6,) per-component weights of ``[x, y, vx, vy, ax, ay]``."""
        p, v, a = self.position_weight, self.velocity_weight, self.acceleration_weight
        return torch.tensor([p, p, v, v, a, a], dtype=torch.float32)


def weighted_l1(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(B,) weighted L1 per sample over the finite target components.

    Args:
        pred: (B, 6) predicted states.
        target: (B, 6) targets, NaN where unknown.
        weights: (6,) per-component weights.
    """
    known = torch.isfinite(target)
    diff = (pred - torch.where(known, target, pred.detach())).abs()
    return (diff * weights.to(pred) * known).sum(dim=-1)


def stt_loss(outputs: dict[str, torch.Tensor], ctx_label: torch.Tensor, ctx_valid: torch.Tensor,
             target_t: torch.Tensor, target_prev: torch.Tensor, config: LossConfig,
             terms: str = "all") -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The total loss and its parts.

    Args:
        outputs: the model's ``logits`` (B, K), ``state_t`` (B, 6) and ``state_prev`` (B, 6).
        ctx_label: (B, K) 1 where the context detection is the track's own detection.
        ctx_valid: (B, K) bool, False for padding.
        target_t: (B, 6) reference-frame gt state at t (NaN where unknown).
        target_prev: (B, 6) gt state at t-1 (NaN rows where the object has no box at t-1).
        config: weights.
        terms: ``"all"`` (joint), ``"assoc"`` (association only) or ``"state"`` (state only).

    Returns:
        The scalar loss, and the unweighted per-sample means ``assoc``, ``state_t``,
        ``state_prev`` (detached).
    """
    b = max(ctx_label.shape[0], 1)
    logits = outputs["logits"]
    safe = torch.where(ctx_valid, logits, torch.zeros_like(logits))
    bce = F.binary_cross_entropy_with_logits(safe, ctx_label.to(logits.dtype), reduction="none")
    assoc = (bce * ctx_valid).sum() / b
    w = config.state_weights()
    l_t = weighted_l1(outputs["state_t"], target_t, w).sum() / b
    l_prev = weighted_l1(outputs["state_prev"], target_prev, w).sum() / b
    state = config.state_t_weight * l_t + config.state_prev_weight * l_prev
    if terms == "all":
        total = config.assoc_weight * assoc + state
    elif terms == "assoc":
        total = config.assoc_weight * assoc
    elif terms == "state":
        total = state
    else:
        raise ValueError(f"unknown loss terms {terms!r}")
    parts = {"assoc": assoc.detach(), "state_t": l_t.detach(), "state_prev": l_prev.detach()}
    return total, parts
