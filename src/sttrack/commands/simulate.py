"""``sttrack simulate``: write a simulated WOD-like dataset folder (DESIGN §4, §6)."""

from __future__ import annotations

from pathlib import Path

import click

from sttrack.data.simulate.config import PROFILE_NAMES


@click.command("simulate")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path),
              help="Output dataset folder (must be absent or empty).")
@click.option("--scenes", default=20, show_default=True, type=click.IntRange(min=1),
              help="Number of segments.")
@click.option("--frames", default=None, type=click.IntRange(min=1),
              help="Frames per segment (10 Hz) [default: 200, or the --config file's].")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Dataset seed; segments are named sim-s<seed>-<index>.")
@click.option("--detector", type=click.Choice(PROFILE_NAMES), default=None,
              help="Detector profile [default: strong, or the --config file's].")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1),
              help="Parallel processes.")
@click.option("--config", "config_path", type=click.Path(path_type=Path, dir_okay=False),
              default=None, help="TOML file with SimConfig fields (world and detector overrides).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def simulate(out: Path, scenes: int, frames: int | None, seed: int, detector: str | None,
             workers: int,
             config_path: Path | None, quiet: bool) -> None:
    """Simulate a WOD-like dataset folder (labels, detections, poses) of driving segments.

    Identical arguments give identical files.
    """
    from sttrack.data.simulate import SimConfig, simulate_dataset

    config = SimConfig.from_toml(config_path) if config_path is not None else None
    if config is None and detector is None:
        detector = "strong"
    if frames is None:
        frames = config.frames if config is not None else 200
    names = simulate_dataset(out, scenes=scenes, frames=frames, seed=seed, detector=detector,
                             workers=workers, progress=not quiet, config=config)
    click.echo(f"wrote {len(names)} segments x {frames} frames to {out}", err=True)
