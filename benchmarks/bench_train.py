"""Training throughput of STT (samples/s) on this machine, for a few model sizes.

    .venv/bin/python benchmarks/bench_train.py [--steps 20] [--batch 512]

Uses a synthetic labelled segment (tests/training/synthetic.py: 100 objects x 200 frames) so it
runs without the simulator; a step is the same work on any data of the same T and K.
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

from sttrack.model.losses import LossConfig, stt_loss  # noqa: E402
from sttrack.model.modules import ModelConfig, STTModel  # noqa: E402
from sttrack.training.samples import SampleConfig, build_samples, make_batch  # noqa: E402

SIZES = {
    "small (D=32, 1+1 layers)": dict(d_model=32, heads=4, ff_dim=64, tf_layers=1, tdi_layers=1),
    "default (D=64, 2+1 layers)": dict(d_model=64, heads=4, ff_dim=128, tf_layers=2, tdi_layers=1),
    "wide (D=128, 2+2 layers)": dict(d_model=128, heads=8, ff_dim=256, tf_layers=2, tdi_layers=2),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    seg = labelled_segment(frames=200, objects=100, seed=1, feature_dim=16)
    samples = build_samples(seg, SampleConfig())
    rng = np.random.default_rng(0)
    print(f"| model | params | ms/step (batch {args.batch}) | samples/s |")
    print("|---|---|---|---|")
    for name, kw in SIZES.items():
        torch.manual_seed(0)
        model = STTModel(ModelConfig(appearance_dim=16, **kw))
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.03)
        times = []
        for step in range(args.steps + 3):
            t0 = time.perf_counter()
            idx = rng.integers(0, len(samples), args.batch)
            b = {k: torch.from_numpy(v) for k, v in make_batch(samples, idx).items() if k != "types"}
            out = model(b["hist_features"], b["hist_valid"], b["hist_dt"], b["ctx_features"],
                        b["ctx_valid"])
            loss, _ = stt_loss(out, b["ctx_label"], b["ctx_valid"], b["target_t"],
                               b["target_prev"], LossConfig())
            opt.zero_grad()
            loss.backward()
            opt.step()
            if step >= 3:
                times.append(time.perf_counter() - t0)
        ms = 1e3 * float(np.median(times))
        n_params = sum(p.numel() for p in model.parameters())
        print(f"| {name} | {n_params:,} | {ms:.0f} | {args.batch / ms * 1e3:.0f} |")


if __name__ == "__main__":
    main()
