"""The STT network (paper §III-B, DESIGN §7): DE, TF, TSD and TDI.

- **Detection Encoder (DE)**: an MLP over the feature vector of
  :func:`sttrack.model.features.detection_features` (geometry relative to the track's reference
  point, size, heading, appearance with presence flag, detector motion with presence flag, time
  offset, score, type) -> ``D``-dim embedding.
- **Temporal Fusion (TF)**: the T history embeddings plus a sinusoidal encoding of their time
  offsets, and one learned aggregation token, go through ``tf_layers - 1`` pre-norm
  self-attention layers and a last layer computed for the aggregation token only (its other
  outputs would be unused); padded history slots (short tracks, gaps at the end of the window)
  are masked as keys, so they never reach a valid token. The aggregation token's output is the
  track query ``Q`` (B, D).
- **Track State Decoder (TSD)**: MLP(Q) -> state ``[x, y, vx, vy, ax, ay]`` at the query time.
- **Track-Detection Interaction (TDI)**: the query and its K context-detection embeddings go
  through ``tdi_layers`` transformer layers (padded context slots masked as keys); an MLP over each
  context token joined with the query token gives the association logit, and an MLP over the query
  token the state at t.

States are in the reference frame of :mod:`sttrack.model.features`, in metres, m/s and m/s²; the
heads' outputs are multiplied by ``STATE_SCALE`` so that their raw outputs are of order one.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import TYPE_CHECKING, cast

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from sttrack.model.features import feature_dim
from sttrack.types import FrozenConfig

STATE_SCALE = (1.0, 1.0, 5.0, 5.0, 2.0, 2.0)

EXP_FLOOR = -80.0
"""Floor of the shifted attention scores before ``exp`` in the inference path.

``exp`` of ``-inf`` (masked keys) or of scores below about -87 (results below float32's smallest
normal number) takes torch's slow scalar path: 15-100x the time of ordinary inputs (measured on
this machine's CPU), which made the softmax of TDI's padded (track, slot) layout ~20 % of the
TDI call. After the max is subtracted every score is <= 0 and the largest is 0, so a floor of -80
changes a weight by at most ``exp(-80)`` ~ 2e-35 against a sum >= 1: nothing a float32 result
can show (a masked key's weight goes from 0 to that, times a finite value)."""


@dataclasses.dataclass(frozen=True)
class ModelConfig(FrozenConfig):
    """Size of the network (saved in every checkpoint).

    Attributes:
        d_model: embedding width D.
        heads: attention heads.
        ff_dim: feed-forward width in the transformer layers.
        tf_layers: Temporal Fusion self-attention layers.
        tdi_layers: Track-Detection Interaction layers.
        track_length: T, history detections per track.
        context_size: K, context detections per track.
        appearance_dim: F, size of the detections' appearance embedding (0: none).
        time_freqs: sinusoid frequencies of the time encoding.
    """

    d_model: int = 48
    heads: int = 4
    ff_dim: int = 96
    tf_layers: int = 2
    tdi_layers: int = 1
    track_length: int = 10
    context_size: int = 20
    appearance_dim: int = 0
    time_freqs: int = 8

    def __post_init__(self) -> None:
        if self.d_model % self.heads:
            raise ValueError("d_model must be a multiple of heads")
        if min(self.d_model, self.heads, self.ff_dim, self.track_length, self.context_size) < 1:
            raise ValueError("sizes must be positive")
        if self.tf_layers < 1 or self.tdi_layers < 1 or self.appearance_dim < 0:
            raise ValueError("need at least one TF and one TDI layer, appearance_dim >= 0")


def _mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.GELU(), nn.Linear(d_hidden, d_out))


class _PoolLayer(nn.Module):
    """A pre-norm transformer layer computed for the first (aggregation) token only.

    The last TF layer's other outputs are never used, so only the aggregation token's query,
    attention and feed-forward are computed (keys and values still come from every valid token).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.norm_q = nn.LayerNorm(d)
        self.norm_kv = nn.LayerNorm(d)
        self.attn = nn.MultiheadAttention(d, cfg.heads, dropout=0.0, batch_first=True)
        self.norm_ff = nn.LayerNorm(d)
        self.ff = _mlp(d, cfg.ff_dim, d)

    def forward(self, tokens: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        """tokens: (B, L, D), pad: (B, L) True for padding -> (B, D) first-token output."""
        q = tokens[:, :1]
        kv = self.norm_kv(tokens)
        h = q + self.attn(self.norm_q(q), kv, kv, key_padding_mask=pad, need_weights=False)[0]
        return (h + self.ff(self.norm_ff(h)))[:, 0]  # type: ignore[no-any-return]


def _layers(cfg: ModelConfig, n: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(cfg.d_model, cfg.heads, cfg.ff_dim, dropout=0.0,
                                       activation="gelu", batch_first=True, norm_first=True)
    # Nested-tensor fast path off: it changes results with padding and is slower for short sets.
    return nn.TransformerEncoder(layer, n, enable_nested_tensor=False)


class STTModel(nn.Module):
    """Detection Encoder, Temporal Fusion, Track State Decoder and Track-Detection Interaction.

    Args:
        config: the network size.
    """

    freqs: torch.Tensor
    state_scale: torch.Tensor

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        d = config.d_model
        c_in = feature_dim(config.appearance_dim)
        self.encoder = nn.Sequential(nn.Linear(c_in, d), nn.GELU(), nn.Linear(d, d), nn.LayerNorm(d))
        self.time_proj = nn.Linear(2 * config.time_freqs, d)
        self.register_buffer(
            "freqs", torch.exp(torch.linspace(math.log(0.5), math.log(20.0), config.time_freqs)),
            persistent=False)
        self.agg_token = nn.Parameter(torch.zeros(1, 1, d))
        self.fusion = _layers(config, config.tf_layers - 1) if config.tf_layers > 1 else None
        self.pool = _PoolLayer(config)
        self.query_norm = nn.LayerNorm(d)
        self.tsd = _mlp(d, d, 6)
        self.query_type = nn.Parameter(torch.zeros(1, 1, d))
        self.interaction = _layers(config, config.tdi_layers)
        self.tdi_norm = nn.LayerNorm(d)
        self.assoc_head = _mlp(2 * d, d, 1)
        self.tdi_state = _mlp(d, d, 6)
        self.register_buffer("state_scale", torch.tensor(STATE_SCALE), persistent=False)
        nn.init.normal_(self.agg_token, std=0.02)
        nn.init.normal_(self.query_type, std=0.02)

    def state_head_parameters(self) -> list[nn.Parameter]:
        """Parameters of the two state heads (TSD and TDI's state MLP), for ``--no-joint``."""
        return [*self.tsd.parameters(), *self.tdi_state.parameters()]

    def encode_detections(self, features: torch.Tensor) -> torch.Tensor:
        """DE. features: (..., C) -> (..., D) embeddings."""
        return self.encoder(features)

    def _time_encoding(self, dt_s: torch.Tensor) -> torch.Tensor:
        angles = dt_s[..., None] * self.freqs
        return self.time_proj(torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1))

    def track_queries(self, hist_features: torch.Tensor, hist_valid: torch.Tensor,
                      hist_dt_s: torch.Tensor) -> torch.Tensor:
        """DE + TF: the track queries.

        Args:
            hist_features: (B, T, C) history detection features.
            hist_valid: (B, T) bool, False for padding.
            hist_dt_s: (B, T) detection time minus query time, seconds.

        Returns:
            (B, D) track queries Q.
        """
        b = hist_features.shape[0]
        tokens = self.encode_detections(hist_features) + self._time_encoding(hist_dt_s)
        tokens = torch.cat([self.agg_token.expand(b, -1, -1), tokens], dim=1)
        pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=hist_valid.device),
                         ~hist_valid], dim=1)
        if self.fusion is not None:
            tokens = self.fusion(tokens, src_key_padding_mask=pad)
        return self.query_norm(self.pool(tokens, pad))

    def decode_state(self, queries: torch.Tensor) -> torch.Tensor:
        """TSD. queries: (B, D) -> (B, 6) state at the query time (reference frame)."""
        return self.tsd(queries) * self.state_scale

    def interact(self, queries: torch.Tensor, ctx_features: torch.Tensor,
                 ctx_valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """TDI.

        Args:
            queries: (B, D) track queries.
            ctx_features: (B, K, C) context detection features.
            ctx_valid: (B, K) bool, False for padding.

        Returns:
            (B, K) association logits (padding: -inf) and (B, 6) states at t.
        """
        logits, token = self._interact_tokens(queries, ctx_features, ctx_valid)
        return logits, self.tdi_state(token) * self.state_scale

    def _interact_tokens(self, queries: torch.Tensor, ctx_features: torch.Tensor,
                         ctx_valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self._tdi_tokens(queries, ctx_features, ctx_valid)
        q, c = out[:, :1], out[:, 1:]
        logits = self.assoc_head(torch.cat([c, q.expand_as(c)], dim=-1))[..., 0]
        return logits.masked_fill(~ctx_valid, float("-inf")), q[:, 0]

    def forward(self, hist_features: torch.Tensor, hist_valid: torch.Tensor,
                hist_dt_s: torch.Tensor, ctx_features: torch.Tensor, ctx_valid: torch.Tensor,
                detach_queries: bool = False) -> dict[str, torch.Tensor]:
        """The training forward pass.

        Args:
            hist_features: (B, T, C).
            hist_valid: (B, T) bool.
            hist_dt_s: (B, T) seconds.
            ctx_features: (B, K, C).
            ctx_valid: (B, K) bool.
            detach_queries: feed the state heads with frozen queries (``--no-joint`` head fit).

        Returns:
            ``logits`` (B, K), ``state_t`` (B, 6) from TDI, ``state_prev`` (B, 6) from TSD.
        """
        if detach_queries:
            with torch.no_grad():
                q = self.track_queries(hist_features, hist_valid, hist_dt_s)
                logits, token = self._interact_tokens(q, ctx_features, ctx_valid)
            return {"logits": logits, "state_t": self.tdi_state(token) * self.state_scale,
                    "state_prev": self.decode_state(q)}
        q = self.track_queries(hist_features, hist_valid, hist_dt_s)
        logits, state_t = self.interact(q, ctx_features, ctx_valid)
        return {"logits": logits, "state_t": state_t, "state_prev": self.decode_state(q)}

    def _tdi_tokens(self, queries: torch.Tensor, ctx_features: torch.Tensor,
                    ctx_valid: torch.Tensor) -> torch.Tensor:
        """(B, 1 + K, D) TDI outputs: the query token, then the context tokens."""
        b = queries.shape[0]
        ctx = self.encode_detections(ctx_features)
        tokens = torch.cat([(queries[:, None] + self.query_type), ctx], dim=1)
        pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=ctx_valid.device), ~ctx_valid],
                        dim=1)
        return self.tdi_norm(self.interaction(tokens, src_key_padding_mask=pad))  # type: ignore[no-any-return]


class STTInference(nn.Module):
    """The online tracker's inference path through a trained :class:`STTModel`.

    The same parameters (shared with ``model``, not copied) and the same math as
    :meth:`STTModel.track_queries` + :meth:`STTModel.decode_state` and :meth:`STTModel.interact`,
    rearranged for the tracker's small batches (~100 tracks, sets of ~10 tokens) on one CPU thread,
    where the cost is in per-(track, head) kernel overhead rather than arithmetic:

    - attention is written out as two batched matmuls and a softmax as ``exp / sum`` (torch's
      fused attention and its softmax cost about 1 µs per (track, head) on sets this small, several
      times the arithmetic); the last TF layer's single-query attention sums heads with a matmul;
    - TDI's per-token work (DE, projections, feed-forward, association head) runs on the valid
      context detections only, packed (P, C); only the attention sees the padded (B, 1 + K) layout;
    - the association head's first layer is split into its context and query halves, so the query
      half is computed once per track instead of once per context detection;
    - TDI's state head, which the tracker does not read, is not computed.

    Outputs equal the training forward's within float32 rounding (tests/model/test_modules.py).
    Layers are pre-norm with GELU and no dropout, as :func:`_layers` builds them.

    Args:
        model: the network (its parameters are used as they are at each call).
    """

    if TYPE_CHECKING:  # buffers; not class annotations, which TorchScript cannot resolve as strings
        freqs: Tensor
        state_scale: Tensor

    def __init__(self, model: STTModel) -> None:
        super().__init__()
        d, h = model.config.d_model, model.config.heads
        self.d_model = d
        self.encoder = model.encoder
        self.time_proj = model.time_proj
        self.agg_token = model.agg_token
        self.fusion = nn.ModuleList(
            [] if model.fusion is None else [_InferenceLayer(x, h) for x in model.fusion.layers])
        self.pool = _InferencePool(model.pool, h)
        self.query_norm = model.query_norm
        self.tsd = model.tsd
        self.query_type = model.query_type
        self.interaction = nn.ModuleList([_InferenceLayer(x, h) for x in model.interaction.layers])
        self.tdi_norm = model.tdi_norm
        self.assoc_in = cast(nn.Linear, model.assoc_head[0])
        self.assoc_out = model.assoc_head[2]
        self.register_buffer("freqs", model.freqs, persistent=False)
        self.register_buffer("state_scale", model.state_scale, persistent=False)

    def forward(self, hist_features: torch.Tensor, hist_valid: torch.Tensor,
                hist_dt_s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """DE + TF + TSD: the track queries and their states.

        Args:
            hist_features: (B, T, C) history detection features.
            hist_valid: (B, T) bool, False for padding.
            hist_dt_s: (B, T) detection time minus query time, seconds.

        Returns:
            (B, D) track queries and (B, 6) states at the query time (reference frame).
        """
        b, t = hist_valid.shape
        d, n = self.d_model, t + 1
        angles = hist_dt_s[..., None] * self.freqs
        tokens = torch.empty(b, n, d, dtype=hist_features.dtype, device=hist_features.device)
        tokens[:, 0] = self.agg_token[0, 0]
        tokens[:, 1:] = self.encoder(hist_features) + self.time_proj(
            torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1))
        pad = torch.cat([torch.zeros_like(hist_valid[:, :1]), ~hist_valid], dim=1)
        mask = torch.zeros(b, n, dtype=tokens.dtype, device=tokens.device).masked_fill_(
            pad, float("-inf"))
        x = tokens.view(b * n, d)
        for layer in self.fusion:
            x = layer(x, None, b, n, mask)
        q = self.query_norm(self.pool(x.view(b, n, d), mask))
        return q, self.tsd(q) * self.state_scale

    @torch.jit.export
    def association_logits(self, queries: torch.Tensor, ctx_features: torch.Tensor,
                           ctx_track: torch.Tensor, ctx_slot: torch.Tensor,
                           k: int) -> torch.Tensor:
        """TDI association logits of packed (track, context detection) pairs.

        Args:
            queries: (B, D) track queries.
            ctx_features: (P, C) features of the pairs' detections.
            ctx_track: (P,) int64 track (row of ``queries``) of each pair.
            ctx_slot: (P,) int64 slot of each pair in its track's context, in [0, K); the slots
                of one track are distinct.
            k: K, the context size (at least the largest slot + 1).

        Returns:
            (P,) association logits.
        """
        b, d, n = queries.shape[0], self.d_model, k + 1
        x = torch.cat([queries + self.query_type[0], self.encoder(ctx_features)])
        pos = torch.cat([torch.arange(b, device=queries.device) * n, ctx_track * n + 1 + ctx_slot])
        mask = torch.full((b * n,), float("-inf"), dtype=x.dtype, device=x.device)
        mask = mask.index_fill_(0, pos, 0.0).view(b, n)
        for layer in self.interaction:
            x = layer(x, pos, b, n, mask)
        x = self.tdi_norm(x)
        w = self.assoc_in.weight
        per_track = F.linear(x[:b], w[:, d:])
        hidden = F.linear(x[b:], w[:, :d], self.assoc_in.bias) + per_track[ctx_track]
        return self.assoc_out(F.gelu(hidden))[:, 0]  # type: ignore[no-any-return]



def inference_module(model: STTModel, script: bool = True) -> STTInference:
    """The online tracker's :class:`STTInference` for ``model``, compiled with TorchScript if ``script``.

    TorchScript runs the same aten ops as eager mode (it fuses nothing on CPU), so the results are
    the same; it saves the Python dispatch of the ~80 small ops of a frame (~10% of the network's
    time). ``torch.jit.script`` is deprecated in torch 2 (it still works in the pinned version);
    its warning is silenced. It needs the module's source: where that is missing (a zipped or
    compiled-only install) the eager module is returned, with a warning.
    """
    module = STTInference(model).eval()
    if not script:
        return module
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return cast(STTInference, torch.jit.script(module))
        except OSError as err:  # torch.jit cannot read the source
            warnings.warn(f"STT inference runs in eager mode: TorchScript failed ({err})",
                          RuntimeWarning, stacklevel=2)
            return module

class _InferenceLayer(nn.Module):
    """A pre-norm :class:`nn.TransformerEncoderLayer` (GELU, no dropout) on packed tokens.

    Args:
        layer: the layer whose parameters are used.
        heads: its attention heads.
    """

    def __init__(self, layer: nn.TransformerEncoderLayer, heads: int) -> None:
        super().__init__()
        self.norm1, self.norm2 = layer.norm1, layer.norm2
        self.self_attn = layer.self_attn
        self.linear1, self.linear2 = layer.linear1, layer.linear2
        self.d_model, self.heads = layer.norm1.normalized_shape[0], heads
        self.scale = (self.d_model // heads) ** -0.5
        self.exp_floor = EXP_FLOOR

    def forward(self, x: Tensor, pos: Tensor | None, b: int, n: int, mask: Tensor) -> Tensor:
        """One layer.

        Args:
            x: (P, D) tokens.
            pos: (P,) index of each token in the padded (B * L) layout; None: x is that layout.
            b: B, sets.
            n: L, tokens per padded set.
            mask: (B, L) additive key mask (0 or -inf).

        Returns:
            (P, D) tokens.
        """
        d, h = self.d_model, self.heads
        attn = self.self_attn
        qkv = F.linear(self.norm1(x), attn.in_proj_weight, attn.in_proj_bias)
        if pos is not None:
            qkv = torch.zeros(b * n, 3 * d, dtype=x.dtype, device=x.device).index_copy_(0, pos, qkv)
        qkv = qkv.view(b, n, 3, h, d // h).permute(2, 0, 3, 1, 4)
        s = torch.matmul(qkv[0], qkv[1].transpose(-1, -2)).mul_(self.scale).add_(
            mask[:, None, None, :])
        s = s.sub_(s.amax(dim=-1, keepdim=True)).clamp_min_(self.exp_floor).exp_()
        a = torch.matmul(s.div_(s.sum(dim=-1, keepdim=True)), qkv[2])
        a = a.transpose(1, 2).reshape(b * n, d)
        if pos is not None:
            a = a.index_select(0, pos)
        x = x + attn.out_proj(a)
        return x + self.linear2(F.gelu(self.linear1(self.norm2(x))))  # type: ignore[no-any-return]


class _InferencePool(nn.Module):
    """:class:`_PoolLayer` with its single-query attention written out (heads summed by a matmul).

    Args:
        pool: the layer whose parameters are used.
        heads: its attention heads.
    """

    if TYPE_CHECKING:
        head_sum: Tensor

    def __init__(self, pool: _PoolLayer, heads: int) -> None:
        super().__init__()
        self.norm_q, self.norm_kv, self.norm_ff = pool.norm_q, pool.norm_kv, pool.norm_ff
        self.attn, self.ff = pool.attn, pool.ff
        d = pool.norm_q.normalized_shape[0]
        self.d_model, self.scale = d, (d // heads) ** -0.5
        self.exp_floor = EXP_FLOOR
        # (D, H) indicator of each embedding column's head.
        self.register_buffer("head_sum", torch.eye(heads).repeat_interleave(d // heads, dim=0),
                             persistent=False)

    def forward(self, tokens: Tensor, mask: Tensor) -> Tensor:
        """tokens: (B, L, D), mask: (B, L) additive key mask -> (B, D) first-token output."""
        d = self.d_model
        w, bias = self.attn.in_proj_weight, self.attn.in_proj_bias
        q = tokens[:, 0]
        query = F.linear(self.norm_q(q), w[:d], bias[:d]) * self.scale
        kv = F.linear(self.norm_kv(tokens), w[d:], bias[d:])
        s = torch.matmul(query[:, None, :] * kv[..., :d], self.head_sum).add_(mask[..., None])
        s = s.sub_(s.amax(dim=1, keepdim=True)).clamp_min_(self.exp_floor).exp_()
        weights = torch.matmul(s.div_(s.sum(dim=1, keepdim=True)), self.head_sum.t())
        h = q + self.attn.out_proj((weights * kv[..., d:]).sum(dim=1))
        return h + self.ff(self.norm_ff(h))  # type: ignore[no-any-return]
