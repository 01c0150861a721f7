"""``sttrack track``: run a registered tracker over every segment of a dataset folder."""

from __future__ import annotations

from pathlib import Path

import click

from sttrack.commands._common import fresh_output_dir, write_json_atomic
from sttrack.data.io import DatasetFolder
from sttrack.tracking.base import TRACKERS, track_folder


@click.command("track", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--data", type=click.Path(path_type=Path), required=True, metavar="DIR",
              help="Dataset folder (poses/, detections/ and optionally labels/).")
@click.option("--tracker", "tracker_name", type=click.Choice(sorted(TRACKERS)), required=True,
              help="Which tracker to run.")
@click.option("--out", type=click.Path(path_type=Path), required=True, metavar="TRACKS",
              help="Tracks folder to create (must be absent or empty): OUT/<segment>.parquet.")
@click.option("--checkpoint", type=click.Path(path_type=Path), default=None, metavar="FILE",
              help="Model checkpoint for learned trackers (default: the shipped one).")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              metavar="FILE.toml",
              help="Tracker config (default: the shipped, tuned one; for kf / state-head the "
                   "[kf] / [state-head] table of the file, else its top level).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Segments tracked in parallel processes.")
@click.option("--stats", "stats_path", type=click.Path(path_type=Path), default=None,
              metavar="FILE.json",
              help='Write {"frames", "step_ms_p50", "step_ms_p99"}: per-frame step() wall time.')
def track(data: Path, tracker_name: str, out: Path, checkpoint: Path | None,
          config_path: Path | None, workers: int, stats_path: Path | None) -> None:
    """Run a tracker (kf, state-head or stt) over a dataset folder."""
    DatasetFolder(data).segment_names()  # a bad data folder fails before OUT is created
    # checked now, created by track_folder once the tracker (config, checkpoint) has loaded
    fresh_output_dir(out, create=False)
    stats = track_folder(data, out, tracker_name, config_path=config_path, checkpoint=checkpoint,
                         workers=workers, progress=True)
    if stats_path is not None:
        write_json_atomic(stats_path, stats)
    click.echo(f"tracked {stats['frames']} frames -> {out} (step p50 {stats['step_ms_p50']:.3f} ms, "
               f"p99 {stats['step_ms_p99']:.3f} ms)", err=True)
