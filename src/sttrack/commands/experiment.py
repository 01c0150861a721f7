"""``sttrack experiment``: reproduce the paper's Tables I, II and III on the simulated benchmark.

A thin layer over :func:`sttrack.experiments.run_experiment`: settings come from the
:class:`~sttrack.experiments.ExperimentConfig` defaults, then ``--config FILE.toml``, then the
flags given on the command line.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from pathlib import Path
from typing import Any

import click

from sttrack.experiments import ROBUSTNESS_TITLE, ExperimentConfig

_DEFAULTS = ExperimentConfig()


def _child_pids() -> list[int]:
    """Every live child process of this one (Linux ``/proc``; elsewhere the registered ones).

    ``multiprocessing.active_children()`` alone misses a worker whose ``fork()`` has returned but
    which is not registered yet — the window a SIGTERM can land in while a pool starts.
    """
    me = os.getpid()
    proc = Path("/proc")
    if not (proc / str(me) / "stat").exists():
        return [c.pid for c in multiprocessing.active_children() if c.pid is not None]
    pids = []
    for stat in proc.glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # the process ended while we looked
        if int(fields[1]) == me:
            pids.append(int(stat.parent.name))
    return pids


def _abort(signum: int, frame: object) -> None:
    """SIGTERM: kill every worker process (registered or not), then the pipeline's abort.

    An orphaned worker (forked by a pool but not yet registered when the signal came) waited
    forever on its task queue and kept stderr open, so a caller waiting for the run to end hung.
    SIGKILL cannot be ignored or delayed by a busy worker; the killed children stay zombies until
    this process exits, so their ids are not reused by the signals sent after.
    """
    from sttrack.pipeline import abort_on_sigterm

    if multiprocessing.parent_process() is None:
        for pid in _child_pids():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    abort_on_sigterm(signum, frame)


def _d(name: str) -> str:
    return f" [default: {getattr(_DEFAULTS, name)}]."


@click.command("experiment", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("tables", nargs=-1, required=True,
                metavar="table1|table2|table3|robustness|all...")
@click.option("--out", required=True, type=click.Path(path_type=Path), metavar="DIR",
              help="Run folder (absent or empty; an earlier experiment run is replaced only "
                   "with --replace).")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              metavar="FILE.toml", help="ExperimentConfig keys (flags given here override them).")
@click.option("--val-scenes", type=click.IntRange(min=1), default=None,
              help="Segments per validation split" + _d("val_scenes"))
@click.option("--val-frames", type=click.IntRange(min=2), default=None,
              help="Frames per validation segment, 10 Hz" + _d("val_frames"))
@click.option("--seed", "val_seed", type=click.IntRange(1, 999), default=None,
              help="Validation seed, 1..999, never used for training or tuning" + _d("val_seed"))
@click.option("--train-scenes", type=click.IntRange(min=1), default=None,
              help="Segments per training split of the ablations" + _d("train_scenes"))
@click.option("--train-frames", type=click.IntRange(min=2), default=None,
              help="Frames per training segment" + _d("train_frames"))
@click.option("--train-seed", type=click.IntRange(min=1000), default=None,
              help="Training seed, >= 1000: simulation and training" + _d("train_seed"))
@click.option("--train-steps", type=click.IntRange(min=1), default=None,
              help="Optimizer steps of EVERY ablation checkpoint (the same budget for each "
                   "row)" + _d("train_steps"))
@click.option("--train-batch", type=click.IntRange(min=1), default=None,
              help="Batch size of the ablation trainings" + _d("train_batch"))
@click.option("--train-config", type=click.Path(path_type=Path), default=None,
              metavar="FILE.toml", help="TrainConfig the ablations start from (sttrack train "
                                        "--config format).")
@click.option("--checkpoint", default=None, metavar="FILE|ablation",
              help="STT checkpoint of Tables I and II: a file, or 'ablation' for the "
                   "experiment's own T=10 checkpoint [default: the shipped one].")
@click.option("--kf-config", type=click.Path(path_type=Path), default=None, metavar="FILE.toml",
              help="Config of the kf and state-head trackers [default: the shipped one].")
@click.option("--level", type=click.Choice(["1", "2"]), default=None,
              help="Difficulty level" + _d("level"))
@click.option("--workers", type=click.IntRange(1, 256), default=None,
              help="Processes for simulation, tracking and evaluation" + _d("workers"))
@click.option("--train-threads", type=click.IntRange(1, 256), default=None,
              help="Torch threads of each training" + _d("train_threads"))
@click.option("--keep-cache", is_flag=True, default=None,
              help="Keep the training sample caches in --out (large; deleted by default).")
@click.option("--replace", is_flag=True, help="Replace an earlier experiment run in --out.")
@click.option("--dry-run", is_flag=True,
              help="Print the equivalent stage-by-stage commands and exit without running.")
def experiment(tables: tuple[str, ...], out: Path, config_path: Path | None, replace: bool,
               dry_run: bool, **flags: Any) -> None:
    """Reproduce the paper's Tables I, II and III (and our robustness table) on the simulator.

    TABLES: table1 (association), table2 (MOTP_S), table3 (ablations: joint optimisation,
    track length 3/5/10/20, strong vs weak detector), or all (these three); robustness (STT vs
    KF on the validation split, yaw-rotated copies of it, without appearance features, without
    detector motion, with frames dropped, and on the weak detector; angles and share of dropped
    frames from --config: robustness_yaw_deg, robustness_drop_percent).

    Simulates seeded validation and training splits, trains one STT checkpoint per ablation
    (all with the same --train-steps budget), tracks and evaluates every run, and writes the
    tables (Markdown and text), results.json, report.md and the equivalent stage-by-stage
    commands (commands.sh) to --out.
    """
    from sttrack.errors import InputError
    from sttrack.experiments import commands_script, expand_tables, plan, run_experiment

    expand_tables(tables)  # unknown names fail before anything else
    config = ExperimentConfig.from_toml(config_path) if config_path else _DEFAULTS
    changes = {k: v for k, v in flags.items() if v is not None}
    if "level" in changes:
        changes["level"] = int(changes["level"])
    for key in ("train_config", "kf_config"):
        if key in changes:
            changes[key] = str(changes[key])
    try:
        config = config.replace(**changes)
    except ValueError as exc:
        raise InputError(f"invalid setting: {exc}") from None
    if dry_run:
        click.echo(commands_script(plan(tables, config), config, out), nl=False)
        return
    # SIGTERM (a job scheduler's stop): workers are killed, the staging folder is removed, exit
    # status 130.
    previous = signal.signal(signal.SIGTERM, _abort)
    try:
        result = run_experiment(tables, out, config, replace_previous_run=replace,
                                argv=["sttrack", "experiment", *sys.argv[2:]]
                                if len(sys.argv) > 1 and sys.argv[1] == "experiment" else None)
    finally:
        signal.signal(signal.SIGTERM, previous)
    for name, title in (("table1", "Table I: association (LEVEL_2, %)"),
                        ("table2", "Table II: state accuracy (MOTP_S)"),
                        ("table3", "Table III: ablations (LEVEL_2, %)"),
                        ("robustness", ROBUSTNESS_TITLE)):
        if name in result.tables:
            click.echo(title)
            click.echo((out / f"{name}.txt").read_text())
    failed = [c for c in result.checks if c.holds is False]
    click.echo(f"{len(result.checks) - len(failed)}/{len(result.checks)} targets and trends "
               f"hold (see {out / 'report.md'}); total {result.seconds['total']:.0f} s")
