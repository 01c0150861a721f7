"""``sttrack demo``: the README's main job, on the embedded defaults.

Simulates a seeded validation split (strong detector profile, seeds never used for training or
tuning), runs the ``kf``, ``state-head`` and ``stt`` trackers (the latter with the checkpoint
shipped in the package), evaluates them, prints the paper's Tables I and II side by side, and
writes a report folder with the tables in Markdown and plots, and the HTML replay of its first
segment (``report/replay/<segment>.html``, linked from ``report.md``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

DEMO_SEED = 42
"""Validation seed of the demo split (training uses seeds >= 1000, KF tuning its own seeds)."""


@click.command("demo")
@click.option("--out", "out", type=click.Path(path_type=Path), default=Path("sttrack-demo"),
              show_default=True,
              help="Run folder (replaced if it holds an earlier demo; else must be absent or empty).")
@click.option("--scenes", type=click.IntRange(1, 10_000), default=6, show_default=True,
              help="Number of simulated validation segments.")
@click.option("--frames", type=click.IntRange(2, 100_000), default=200, show_default=True,
              help="Frames per segment (10 Hz).")
@click.option("--seed", type=int, default=DEMO_SEED, show_default=True, help="Simulation seed.")
@click.option("--workers", type=click.IntRange(1, 256), default=2, show_default=True,
              help="Parallel processes (segments).")
@click.option("--trackers", default="kf,state-head,stt", show_default=True,
              help="Comma-separated trackers to compare.")
def demo(out: Path, scenes: int, frames: int, seed: int, workers: int, trackers: str) -> None:
    """Simulate a validation split, track it with every tracker, evaluate, report."""
    from sttrack.data.io import DatasetFolder, read_table
    from sttrack.data.schema import TableKind
    from sttrack.data.simulate import simulate_dataset
    from sttrack.errors import InputError
    from sttrack.metrics import EvalConfig
    from sttrack.pipeline import staged_output, track_and_evaluate
    from sttrack.report.markdown import write_report
    from sttrack.report.tables import table_i, table_ii
    from sttrack.tracking.base import TRACKERS
    from sttrack.view.run import write_views

    names = [t.strip() for t in trackers.split(",") if t.strip()]
    unknown = [t for t in names if t not in TRACKERS]
    if unknown or not names:
        raise InputError(f"unknown tracker(s) {', '.join(unknown) or '(none)'}; "
                         f"known: {', '.join(TRACKERS)}", path="--trackers")
    start = time.perf_counter()
    with staged_output(out, replace_previous_run=True) as tmp:
        data_dir = tmp / "data"
        click.echo(f"Simulating {scenes} segments x {frames} frames (seed {seed}, strong profile)",
                   err=True)
        simulate_dataset(data_dir, scenes=scenes, frames=frames, seed=seed, detector="strong",
                         workers=workers, progress=True)
        runs = track_and_evaluate(data_dir, tmp, names, workers=workers)
        results = {r.name: r.result for r in runs}
        folder = DatasetFolder(data_dir)
        segment = folder.read_segment(folder.segment_names()[0])
        tracks = {r.name: read_table(r.tracks_dir / f"{segment.name}.parquet", TableKind.TRACKS)
                  for r in runs}
        timing = "\n".join(
            f"| {r.name} | {r.stats['frames']} | {r.stats['step_ms_p50']:.3f} | "
            f"{r.stats['step_ms_p99']:.3f} | {r.seconds:.1f} |" for r in runs)
        setup = (
            f"Simulated validation split: {scenes} segments x {frames} frames at 10 Hz, strong "
            f"detector profile, seed {seed} (never used for training or tuning). Evaluation at "
            "LEVEL_2, best score cutoff per class and metric.\n\nCommand: `sttrack demo "
            f"--scenes {scenes} --frames {frames} --seed {seed}`\n\n"
            "| tracker | frames | step p50 (ms) | step p99 (ms) | track + eval (s) |\n"
            "|---|---|---|---|---|\n" + timing + "\n"
        )
        cfg = EvalConfig()
        bins = {c: (cfg.static_speed_mps[c], cfg.fast_speed_mps[c]) for c in cfg.static_speed_mps}
        # The replay's events use the cutoffs the evaluation above chose (no second evaluation).
        cutoffs = {r.name: {c: r.result["classes"].get(c, {}).get("score_cutoff", 0.0)
                            for c in cfg.static_speed_mps} for r in runs}
        replay = write_views(data_dir, {r.name: r.tracks_dir for r in runs}, tmp / "report" / "replay",
                             segments=[segment.name], formats=["html"], cutoffs=cutoffs)
        write_report(tmp / "report", results, segment, tracks, extra_sections={"Setup": setup},
                     title="sttrack demo: KF vs state head vs STT", speed_bins_mps=bins,
                     replays=[(segment.name, f"replay/{p.name}") for p in replay])
    click.echo("")
    click.echo("Table I: association (LEVEL_2, %)")
    click.echo(table_i(results, fmt="text"))
    click.echo("")
    click.echo("Table II: state accuracy (MOTP_S, m/s and m/s^2; counts of large errors)")
    click.echo(table_ii(results, fmt="text"))
    click.echo("")
    click.echo(f"Report: {out / 'report' / 'report.md'}  ({time.perf_counter() - start:.0f} s)")
    sys.stdout.flush()
