"""The STT training loop: one code path for one CPU process and for ``torchrun`` (DDP).

Recipe (paper §IV, DESIGN §7): loss of :mod:`sttrack.model.losses`; AdamW (weight decay 0.03);
learning rate ``lr`` with ``warmup_steps`` linear warm-up, then linear decay to
``lr * lr_end_factor`` at ``steps``; global batch ``batch_size``. Every setting lives in the
frozen :class:`TrainConfig` (loadable from TOML) that is saved in the checkpoint.

Data: the labelled segments are split by a hash of their names into training and validation
parts (or a separate validation folder is given). Each epoch visits the training segments in a
seeded random order, ``buffer_segments`` at a time (a shuffle buffer, so a split of any size
streams from the per-segment sample cache without being held in memory), and cuts shuffled global
batches from each buffer. Appearance embeddings and detector motion are dropped per sample with
probabilities ``appearance_dropout`` / ``motion_dropout``, so the model also works on detections
without them (WOD prediction files). All randomness derives from ``seed`` and the step, so a run is
deterministic, and a resumed run replays the data stream to continue exactly.

Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1) the process group is initialised (NCCL on
GPU, gloo on CPU), the model is wrapped in ``DistributedDataParallel`` and each rank takes an
equal contiguous shard of every global batch; the loss is a mean over samples, so averaged
gradients equal the single-process gradient of the global batch. Rank 0 alone writes checkpoints,
TensorBoard logs and the progress bar.

``joint = false`` (``--no-joint``, Table III): the first ``1 - head_fraction`` of the steps train
the association loss only; the rest fit the two state heads on frozen track queries with a fresh
AdamW over the head parameters.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sttrack.data.io import DatasetFolder
from sttrack.errors import InputError
from sttrack.model.checkpoint import read_checkpoint, save_checkpoint
from sttrack.model.losses import LossConfig, stt_loss
from sttrack.model.modules import ModelConfig, STTModel
from sttrack.training.samples import SampleCache, SampleConfig, SampleSet, make_batch
from sttrack.types import FrozenConfig


@dataclasses.dataclass(frozen=True)
class TrainConfig(FrozenConfig):
    """Everything a training run depends on.

    In TOML: top-level keys, and ``[model]``, ``[samples]`` and ``[loss]`` tables.

    Attributes:
        model: network size (``track_length`` / ``context_size`` are taken from ``samples``).
        samples: sample building.
        loss: loss weights.
        seed: seed of initialisation, data order and feature dropout.
        steps: optimizer steps.
        batch_size: global batch (split across DDP ranks; must be divisible by their number).
        lr: peak learning rate.
        weight_decay: AdamW weight decay.
        warmup_steps: linear warm-up steps.
        lr_end_factor: learning rate at the last step, as a fraction of ``lr``.
        grad_clip: gradient-norm clip (0: none).
        joint: joint association + state training (False: ``--no-joint``).
        head_fraction: with ``joint = false``, the fraction of steps that fit the state heads.
        appearance_dropout: probability of dropping a sample's appearance embeddings.
        motion_dropout: probability of dropping a sample's detector velocity/acceleration.
        val_fraction: share of segments held out for validation (by name hash).
        val_samples: validation samples evaluated each time (fixed subset).
        val_every: steps between validations (0: only at the end).
        checkpoint_every: steps between checkpoints (0: only at the end).
        log_every: steps between TensorBoard scalars.
        buffer_segments: segments per shuffle buffer.
        threads: torch CPU threads per process (0: torch's default; 1 suits a shared 2-core machine).
    """

    model: ModelConfig = ModelConfig()
    samples: SampleConfig = SampleConfig()
    loss: LossConfig = LossConfig()
    seed: int = 0
    steps: int = 16000
    batch_size: int = 512
    lr: float = 1e-3
    weight_decay: float = 0.03
    warmup_steps: int = 500
    lr_end_factor: float = 0.1
    grad_clip: float = 1.0
    joint: bool = True
    head_fraction: float = 0.25
    appearance_dropout: float = 0.3
    motion_dropout: float = 0.2
    val_fraction: float = 0.1
    val_samples: int = 4096
    val_every: int = 500
    checkpoint_every: int = 500
    log_every: int = 20
    buffer_segments: int = 16
    threads: int = 1

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError("steps, batch_size and lr must be positive")
        if not 0.0 <= self.head_fraction < 1.0:
            raise ValueError("head_fraction must be in [0, 1)")
        if not (0 <= self.appearance_dropout <= 1 and 0 <= self.motion_dropout <= 1):
            raise ValueError("dropout probabilities must be in [0, 1]")

    def lr_at(self, step: int) -> float:
        """Learning rate of an optimizer step (0-based)."""
        if step < self.warmup_steps:
            return self.lr * (step + 1) / self.warmup_steps
        span = max(self.steps - self.warmup_steps, 1)
        frac = min((step - self.warmup_steps) / span, 1.0)
        return self.lr * (1.0 - (1.0 - self.lr_end_factor) * frac)

    @property
    def assoc_steps(self) -> int:
        """Steps of the association phase (all of them when joint)."""
        return self.steps if self.joint else int(round(self.steps * (1.0 - self.head_fraction)))


# ---------------------------------------------------------------------------------------------
# Data


def split_segments(names: list[str], val_fraction: float) -> tuple[list[str], list[str]]:
    """Deterministic train / validation split by a hash of the names (independent of order).

    Returns:
        Training names and validation names (at least one of each when there are >= 2 segments
        and ``val_fraction`` > 0).
    """
    if val_fraction <= 0 or len(names) < 2:
        return list(names), []
    n_val = min(len(names) - 1, max(1, int(round(val_fraction * len(names)))))
    by_hash = sorted(names, key=lambda n: (zlib.crc32(n.encode()), n))
    val = set(by_hash[:n_val])
    return [n for n in names if n not in val], [n for n in names if n in val]


class BatchStream:
    """The deterministic stream of global batches (see the module docstring).

    Args:
        cache: the sample cache.
        names: training segments.
        counts: samples per segment.
        batch_size: global batch size.
        buffer_segments: segments per shuffle buffer.
        seed: the run's seed.
    """

    def __init__(self, cache: SampleCache, names: list[str], counts: dict[str, int],
                 batch_size: int, buffer_segments: int, seed: int) -> None:
        self.cache, self.names, self.counts = cache, list(names), counts
        self.batch_size, self.buffer, self.seed = batch_size, max(1, buffer_segments), seed
        if sum(counts[n] for n in names) == 0:
            raise InputError("the training segments yield no samples (no detection could be "
                             "matched to a labelled track)", path=cache.folder.root)

    def batches(self, skip: int = 0) -> Iterator[tuple[SampleSet, np.ndarray]]:
        """Yields (sample set, global batch indices) forever, after skipping ``skip`` batches."""
        epoch = 0
        while True:
            rng = np.random.default_rng([self.seed, epoch])
            order = [self.names[i] for i in rng.permutation(len(self.names))]
            for c in range(0, len(order), self.buffer):
                chunk = [n for n in order[c:c + self.buffer] if self.counts[n]]
                total = sum(self.counts[n] for n in chunk)
                if total == 0:
                    continue
                perm = rng.permutation(total)
                n_batches = max(1, total // self.batch_size)
                if skip >= n_batches:
                    skip -= n_batches
                    continue
                samples = SampleSet.concat([self.cache.get(n) for n in chunk])
                idx = np.resize(perm, n_batches * self.batch_size).reshape(n_batches, -1)
                for i in range(skip, n_batches):
                    yield samples, idx[i]
                skip = 0
            epoch += 1


def _dropout_masks(config: TrainConfig, step: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng([config.seed, 7919, step])
    return rng.random(b) < config.appearance_dropout, rng.random(b) < config.motion_dropout


def _to_torch(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()
            if k != "types"}


def _forward(model: torch.nn.Module, t: dict[str, torch.Tensor], detach: bool = False
             ) -> dict[str, torch.Tensor]:
    return model(t["hist_features"], t["hist_valid"], t["hist_dt"], t["ctx_features"],  # type: ignore[no-any-return]
                 t["ctx_valid"], detach_queries=detach)


# ---------------------------------------------------------------------------------------------
# Validation


@torch.no_grad()
def evaluate(model: STTModel, samples: SampleSet, config: TrainConfig, device: torch.device,
             drop_appearance: bool = False) -> dict[str, float]:
    """Validation metrics over a sample set.

    Args:
        model: the network.
        samples: validation samples.
        config: the run's config (loss weights, batch size).
        device: where the model lives.
        drop_appearance: evaluate as if the detector gave no appearance embeddings.

    Returns:
        ``loss``, ``assoc``, ``state_t``, ``state_prev`` (the loss terms), ``assoc_accuracy``
        (samples whose best context detection is right: the own detection when it is in the
        context with probability > 0.5, or none above 0.5 when it is not), and the mean L2 errors
        of the TDI state at t: ``pos_err_m``, ``vel_err_mps``, ``acc_err_mps2``, and of the TSD
        velocity at t-1: ``vel_prev_err_mps``.
    """
    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    n_total = 0
    for start in range(0, len(samples), config.batch_size):
        idx = np.arange(start, min(start + config.batch_size, len(samples)))
        da = np.full(len(idx), drop_appearance)
        t = _to_torch(make_batch(samples, idx, drop_appearance=da), device)
        out = _forward(model, t)
        _, parts = stt_loss(out, t["ctx_label"], t["ctx_valid"], t["target_t"], t["target_prev"],
                            config.loss)
        n = len(idx)
        prob = torch.sigmoid(out["logits"])
        best_p, best = prob.max(dim=1)
        has_own = t["ctx_label"].sum(dim=1) > 0
        own_slot = t["ctx_label"].argmax(dim=1)
        correct = torch.where(has_own, (best == own_slot) & (best_p > 0.5), best_p <= 0.5)
        err = (out["state_t"] - t["target_t"]).reshape(n, 3, 2).norm(dim=-1)
        err_prev = (out["state_prev"] - t["target_prev"]).reshape(n, 3, 2).norm(dim=-1)
        values = {
            "assoc": parts["assoc"].item() * n, "state_t": parts["state_t"].item() * n,
            "state_prev": parts["state_prev"].item() * n,
            "assoc_accuracy": correct.float().sum().item(),
            "pos_err_m": torch.nan_to_num(err[:, 0]).sum().item(),
            "vel_err_mps": torch.nan_to_num(err[:, 1]).sum().item(),
            "acc_err_mps2": torch.nan_to_num(err[:, 2]).sum().item(),
            "vel_prev_err_mps": torch.nan_to_num(err_prev[:, 1]).sum().item(),
            "_n_state": torch.isfinite(err[:, 1]).sum().item(),
            "_n_state_prev": torch.isfinite(err_prev[:, 1]).sum().item(),
        }
        for k, v in values.items():
            sums[k] = sums.get(k, 0.0) + v
        n_total += n
    model.train(was_training)
    # state errors average over the samples with a target (false tracks and rows without a box
    # at t-1 have none), everything else over all samples
    n_state, n_prev = sums.pop("_n_state", 0.0), sums.pop("_n_state_prev", 0.0)
    per = {"pos_err_m": n_state, "vel_err_mps": n_state, "acc_err_mps2": n_state,
           "vel_prev_err_mps": n_prev}
    metrics = {k: v / max(per.get(k, n_total), 1) for k, v in sums.items()}
    lc = config.loss
    metrics["loss"] = (lc.assoc_weight * metrics.get("assoc", 0.0)
                       + lc.state_t_weight * metrics.get("state_t", 0.0)
                       + lc.state_prev_weight * metrics.get("state_prev", 0.0))
    return metrics


def _validation_set(cache: SampleCache, names: list[str], config: TrainConfig) -> SampleSet | None:
    parts = [cache.get(n) for n in names]
    parts = [p for p in parts if len(p)]
    if not parts:
        return None
    samples = SampleSet.concat(parts)
    if len(samples) > config.val_samples:
        idx = np.sort(np.random.default_rng([config.seed, 31]).choice(
            len(samples), config.val_samples, replace=False))
        samples = dataclasses.replace(
            samples, **{f.name: getattr(samples, f.name)[idx] for f in dataclasses.fields(samples)
                        if f.name not in SampleSet._DET_FIELDS})
    return samples


# ---------------------------------------------------------------------------------------------
# Distributed setup


@dataclasses.dataclass(frozen=True)
class _Dist:
    rank: int
    world: int
    local_rank: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0


def _init_distributed() -> _Dist:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available()
    device = torch.device(f"cuda:{local}") if cuda else torch.device("cpu")
    if world > 1 and not torch.distributed.is_initialized():
        if cuda:
            torch.cuda.set_device(device)
        torch.distributed.init_process_group(backend="nccl" if cuda else "gloo")
    return _Dist(rank, world, local, device)


def _barrier(dist: _Dist) -> None:
    if dist.world > 1:
        torch.distributed.barrier()


# ---------------------------------------------------------------------------------------------
# The loop


def resolve_config(config: TrainConfig, data_dir: str | Path) -> TrainConfig:
    """Fills the model's T, K and appearance size from the samples config and the data."""
    folder = DatasetFolder(data_dir)
    names = folder.segment_names()
    seg = folder.read_segment(names[0])
    feats = seg.detections.features
    appearance_dim = 0 if feats is None else int(feats.shape[1])
    model = config.model.replace(track_length=config.samples.track_length,
                                 context_size=config.samples.context_size,
                                 appearance_dim=appearance_dim)
    return config.replace(model=model)


def train(data_dir: str | Path, out: str | Path, config: TrainConfig, *,
          val_dir: str | Path | None = None, cache_dir: str | Path | None = None,
          log_dir: str | Path | None = None, resume: bool = False,
          progress: bool = True, stop_after: int | None = None) -> dict[str, Any]:
    """Trains STT and writes the checkpoint.

    Args:
        data_dir: labelled dataset folder.
        out: the checkpoint file (rewritten atomically every ``checkpoint_every`` steps).
        config: the run's settings.
        val_dir: a separate labelled validation folder (default: held-out segments of data_dir).
        cache_dir: sample cache folder (default: ``<out>.cache`` next to the checkpoint).
        log_dir: TensorBoard folder (default: ``<out>.tb``; empty string: no logs).
        resume: continue the run saved in ``out`` exactly where it stopped.
        progress: show a progress bar (rank 0).
        stop_after: stop (with a checkpoint) after this many steps of this invocation, e.g. to
            split a run into time slices; ``resume`` continues it.

    Returns:
        Summary: ``steps``, ``seconds``, ``samples_per_s``, ``train_samples``, last ``val``
        metrics (and ``val_no_appearance`` when the data has embeddings).
    """
    out = Path(out)
    dist = _init_distributed()
    if config.batch_size % dist.world:
        raise InputError(f"batch_size {config.batch_size} is not divisible by the "
                         f"{dist.world} processes")
    folder = DatasetFolder(data_dir)
    if not folder.has_labels:
        raise InputError("training needs a labelled dataset folder (no labels/ sub-folder)",
                         path=folder.root)
    start_step = 0
    payload: dict[str, Any] | None = None
    if resume:
        payload = read_checkpoint(out)
        if "training" not in payload:
            raise InputError("checkpoint holds no training state to resume", path=out)
        saved = TrainConfig.from_dict(payload["train_config"], where=str(out))
        # The saved run's config wins, except for the number of steps (so a run can be extended).
        config = saved.replace(steps=config.steps) if config.steps > saved.steps else saved
        start_step = int(payload["training"]["step"])
    else:
        config = resolve_config(config, data_dir)
    if config.threads:
        torch.set_num_threads(config.threads)

    names = folder.segment_names()
    if val_dir is None:
        train_names, val_names = split_segments(names, config.val_fraction)
        val_cache = None
    else:
        train_names, val_names = names, DatasetFolder(val_dir).segment_names()
        val_cache = SampleCache(val_dir, Path(cache_dir or f"{out}.cache") / "val", config.samples)
    cache = SampleCache(data_dir, cache_dir or f"{out}.cache", config.samples)
    val_cache = val_cache or cache

    from tqdm import tqdm

    # Rank 0 builds the cache first; the others then read it.
    if dist.main:
        for n in tqdm(train_names, desc="samples", unit="seg", disable=not progress, leave=False):
            cache.get(n)
    _barrier(dist)
    counts = {n: len(cache.get(n)) for n in train_names}
    val_set = _validation_set(val_cache, val_names, config) if dist.main else None

    torch.manual_seed(config.seed)
    model = STTModel(config.model).to(dist.device)
    if payload is not None:
        model.load_state_dict(payload["model"])
    ddp: torch.nn.Module = model
    if dist.world > 1:
        ddp = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[dist.device.index] if dist.device.type == "cuda" else None,
            find_unused_parameters=not config.joint)

    def make_optimizer(phase: str) -> torch.optim.Optimizer:
        params = model.state_head_parameters() if phase == "heads" else list(model.parameters())
        return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)

    phase = "joint" if config.joint else "assoc"
    if payload is not None:  # the phase the saved optimizer belongs to
        phase = str(payload["training"].get("phase", phase))
    optimizer = make_optimizer(phase)
    if payload is not None:
        optimizer.load_state_dict(payload["training"]["optimizer"])

    writer = None
    if dist.main and log_dir != "":
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(log_dir or f"{out}.tb"))

    stream = BatchStream(cache, train_names, counts, config.batch_size, config.buffer_segments,
                         config.seed).batches(skip=start_step)
    local = config.batch_size // dist.world
    lo, hi = dist.rank * local, (dist.rank + 1) * local
    bar = tqdm(total=config.steps, initial=start_step, desc="train", unit="step",
               disable=not (progress and dist.main))
    summary: dict[str, Any] = {"train_samples": int(sum(counts.values()))}

    def checkpoint(step: int) -> None:
        if dist.main:
            save_checkpoint(out, model, config.to_dict(),
                            {"step": step, "optimizer": optimizer.state_dict(), "phase": phase})

    def validate(step: int) -> None:
        if not dist.main or val_set is None:
            return
        metrics = evaluate(model, val_set, config, dist.device)
        summary["val"] = metrics
        if writer is not None:
            for k, v in metrics.items():
                writer.add_scalar(f"val/{k}", v, step)
        bar.set_postfix(val_acc=f"{metrics['assoc_accuracy']:.3f}",
                        vel=f"{metrics['vel_err_mps']:.2f}")

    model.train()
    t0 = time.perf_counter()
    end = config.steps if stop_after is None else min(config.steps, start_step + stop_after)
    for step in range(start_step, end):
        if not config.joint and phase == "assoc" and step >= config.assoc_steps:
            phase = "heads"
            optimizer = make_optimizer(phase)
        samples, idx = next(stream)
        da, dm = _dropout_masks(config, step, config.batch_size)
        batch = make_batch(samples, idx[lo:hi], da[lo:hi], dm[lo:hi])
        t = _to_torch(batch, dist.device)
        if phase == "heads":
            lr = config.lr * (1.0 - (step - config.assoc_steps) / max(config.steps - config.assoc_steps, 1))
        else:
            lr = config.lr_at(step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        out_t = _forward(ddp, t, detach=phase == "heads")
        terms = {"joint": "all", "assoc": "assoc", "heads": "state"}[phase]
        loss, parts = stt_loss(out_t, t["ctx_label"], t["ctx_valid"], t["target_t"],
                               t["target_prev"], config.loss, terms=terms)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        if not math.isfinite(loss.item()):
            raise FloatingPointError(f"non-finite loss at step {step}")
        done = step + 1
        bar.update(1)
        if writer is not None and (done % config.log_every == 0 or done == config.steps):
            writer.add_scalar("train/loss", loss.item(), done)
            writer.add_scalar("train/lr", lr, done)
            for k, v in parts.items():
                writer.add_scalar(f"train/{k}", v.item(), done)
        if config.val_every and done % config.val_every == 0 and done < end:
            validate(done)
        if config.checkpoint_every and done % config.checkpoint_every == 0 and done < end:
            checkpoint(done)
    seconds = time.perf_counter() - t0
    bar.close()
    validate(end)
    if dist.main and val_set is not None and config.model.appearance_dim:
        summary["val_no_appearance"] = evaluate(model, val_set, config, dist.device,
                                                drop_appearance=True)
    checkpoint(end)
    if writer is not None:
        writer.close()
    _barrier(dist)
    summary.update(steps=end, seconds=seconds,
                   samples_per_s=(end - start_step) * config.batch_size / max(seconds, 1e-9))
    return summary
