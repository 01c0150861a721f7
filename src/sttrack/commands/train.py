"""``sttrack train``: train an STT checkpoint on a labelled dataset folder (thin CLI layer)."""

from __future__ import annotations

from pathlib import Path

import click

from sttrack.errors import InputError


@click.command("train")
@click.option("--data", "data_dir", required=True, type=click.Path(path_type=Path),
              help="Labelled dataset folder (labels/, detections/, poses/).")
@click.option("--out", required=True, type=click.Path(path_type=Path),
              help="Checkpoint file to write (rewritten atomically during training).")
@click.option("--steps", type=click.IntRange(min=1), default=None,
              help="Optimizer steps (default: the config's, 16000).")
@click.option("--track-length", type=click.IntRange(min=1), default=None,
              help="History length T (Table III ablation: 3, 5, 10, 20).")
@click.option("--no-joint", is_flag=True,
              help="Association loss only; the state heads are fitted afterwards on frozen "
                   "track queries (Table III ablation).")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="TOML file overriding any TrainConfig field ([model], [samples], [loss] "
                   "tables for the nested ones).")
@click.option("--val-data", "val_dir", type=click.Path(path_type=Path), default=None,
              help="Separate labelled validation folder (default: held-out segments of --data).")
@click.option("--cache-dir", type=click.Path(path_type=Path), default=None,
              help="Sample cache folder (default: CHECKPOINT.cache).")
@click.option("--log-dir", type=click.Path(path_type=Path), default=None,
              help="TensorBoard log folder (default: CHECKPOINT.tb).")
@click.option("--seed", type=int, default=None, help="Seed (default: the config's, 0).")
@click.option("--resume", is_flag=True, help="Continue the run saved in --out exactly.")
@click.option("--summary", "summary_path", type=click.Path(path_type=Path), default=None,
              help="Write the run's summary (throughput, validation metrics) as JSON.")
def train(data_dir: Path, out: Path, steps: int | None, track_length: int | None, no_joint: bool,
          config_path: Path | None, val_dir: Path | None, cache_dir: Path | None,
          log_dir: Path | None, seed: int | None, resume: bool, summary_path: Path | None) -> None:
    """Train an STT checkpoint (also under `torchrun --nproc_per_node N`, with DDP)."""
    from sttrack.commands._common import write_json_atomic
    from sttrack.training.loop import TrainConfig
    from sttrack.training.loop import train as run

    config = TrainConfig.from_toml(config_path) if config_path else TrainConfig()
    if steps is not None:
        config = config.replace(steps=steps)
    if track_length is not None:
        config = config.replace(samples=config.samples.replace(track_length=track_length))
    if no_joint:
        config = config.replace(joint=False)
    if seed is not None:
        config = config.replace(seed=seed)
    if out.exists() and not resume:
        raise InputError("checkpoint exists; pass --resume to continue it or choose another "
                         "--out", path=out)
    if out.is_dir():
        raise InputError("--out must be a file path, not a folder", path=out)
    summary = run(data_dir, out, config, val_dir=val_dir, cache_dir=cache_dir, log_dir=log_dir,
                  resume=resume)
    if summary_path is not None:
        write_json_atomic(summary_path, summary)
    val = summary.get("val", {})
    click.echo(f"wrote {out}: {summary['steps']} steps, {summary['samples_per_s']:.0f} samples/s"
               + (f", val assoc accuracy {val['assoc_accuracy']:.3f}, velocity error "
                  f"{val['vel_err_mps']:.3f} m/s" if val else ""), err=True)
