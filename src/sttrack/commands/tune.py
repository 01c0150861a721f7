"""``sttrack tune``: search a tracker's (kf or stt) settings on a labelled training split."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from sttrack.commands._common import write_json_atomic
from sttrack.data.io import DatasetFolder, write_text_atomic


@click.command("tune", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--data", type=click.Path(path_type=Path), required=True, metavar="DIR",
              help="Labelled dataset folder of the TRAINING split (never the validation split).")
@click.option("--out", type=click.Path(path_type=Path), required=True, metavar="FILE.toml",
              help="Config to write: [kf] and [state-head] tables (--tracker kf) or an [stt] "
                   "table (--tracker stt) with the best parameters.")
@click.option("--tracker", "tracker_name", type=click.Choice(["kf", "stt"]), default="kf",
              show_default=True, help="Tracker whose settings are tuned (stt: association and "
                                      "life cycle only, the model is not touched).")
@click.option("--checkpoint", type=click.Path(path_type=Path), default=None, metavar="FILE.pt",
              help="STT checkpoint (--tracker stt; default: the shipped one).")
@click.option("--frames", "max_frames", type=click.IntRange(min=1), default=None,
              help="Use only the first N frames of each segment.")
@click.option("--start", "start_path", type=click.Path(path_type=Path), default=None,
              metavar="FILE.toml", help="Initial config (default: the tracker's shipped one).")
@click.option("--segments", "max_segments", type=click.IntRange(min=1), default=None,
              help="Use only the first N segments (name order).")
@click.option("--rounds", type=click.IntRange(min=1), default=2, show_default=True,
              help="Coordinate-descent passes over the parameters.")
@click.option("--keys", default=None, metavar="K1,K2,...",
              help="Tune only these dotted keys (e.g. vehicle.q,lifecycle.min_hits).")
@click.option("--level", type=click.Choice(["1", "2"]), default="2", show_default=True,
              help="Difficulty level of the objective.")
@click.option("--log", "log_path", type=click.Path(path_type=Path), default=None,
              metavar="FILE.json", help="Write every trial (key, value, objective, metrics).")
def tune(data: Path, out: Path, tracker_name: str, checkpoint: Path | None,
         max_frames: int | None, start_path: Path | None, max_segments: int | None, rounds: int,
         keys: str | None, level: str, log_path: Path | None) -> None:
    """Tune the kf or stt tracker to maximise mean (MOTA + S-MOTA) / 2 over classes."""
    from tqdm import tqdm

    from sttrack.tracking.kalman import (
        KalmanConfig,
        KalmanTracker,
        load_section,
        packaged_config_path,
        to_toml,
    )
    from sttrack.tracking.tuning import SPACES, head_segment
    from sttrack.tracking.tuning import tune as run_tune

    folder = DatasetFolder(data)
    names = folder.segment_names()
    if not folder.has_labels:
        from sttrack.errors import InputError

        raise InputError("tuning needs labels (no labels/ sub-folder)", path=data)
    names = names[:max_segments] if max_segments else names
    key_list = [k.strip() for k in keys.split(",") if k.strip()] if keys else None
    start: Any
    make_tracker: Callable[[Any], Any]
    if tracker_name == "stt":
        from sttrack.tracking.stt import STTTracker

        base = STTTracker.build(start_path, checkpoint)
        start = base.config
        model, radius = base.model, base.radius

        def make_tracker(config: Any) -> Any:
            return STTTracker(model, config, context_radius_m=radius)
    else:
        where = str(start_path or packaged_config_path())
        start = KalmanConfig.from_dict(load_section(start_path, "kf"), where=where)
        make_tracker = KalmanTracker
    segments = [folder.read_segment(n) for n in tqdm(names, desc="read", unit="seg")]
    if max_frames is not None:
        segments = [head_segment(seg, max_frames) for seg in segments]
    bar = tqdm(desc="tune", unit="trial")

    best = [float("-inf")]

    def report(trial, elapsed):  # type: ignore[no-untyped-def]
        if trial.kept:
            best[0] = trial.objective
        bar.update(1)
        bar.set_postfix_str(f"best {best[0]:.4f}, last {trial.key}={trial.value}")

    config, trials = run_tune(start, segments, rounds=rounds, keys=key_list, level=int(level),
                              progress=report, space=SPACES[tracker_name],
                              make_tracker=make_tracker)
    bar.close()
    final = max((t for t in trials if t.kept), key=lambda t: t.objective)
    frames = f", first {max_frames} frames" if max_frames else ""
    lines = [
        f"{'STT' if tracker_name == 'stt' else 'Kalman-filter'} tracker config written by "
        "`sttrack tune`.",
        f"Tuned on {len(segments)} segment(s) of {data} ({names[0]} .. {names[-1]}{frames}), "
        f"LEVEL_{level}, {len(trials)} trials, {rounds} round(s).",
        "Objective: mean over classes of (MOTA + S-MOTA) / 2 = " f"{final.objective:.4f}.",
        *[f"  {c}: MOTA {m['mota']:.4f}  S-MOTA {m['s_mota']:.4f}" for c, m in final.metrics.items()],
    ]
    arrays: dict[str, str] = {}
    if tracker_name == "stt":
        table = config.to_dict()
        arrays = {k: "[" + ", ".join(repr(float(x)) for x in v) + "]"
                  for k, v in table.items() if isinstance(v, (list, tuple))}
        sections = {"stt": {k: v for k, v in table.items() if k not in arrays}}
    else:
        lines.append("[state-head] shares the association and life cycle of [kf] (only "
                     "reported motion differs).")
        sections = {"kf": config.to_dict(), "state-head": config.to_dict()}
    text = to_toml(sections, header="\n".join(lines))
    if arrays:  # to_toml writes scalars only: the [stt] table's float arrays go right after it
        text = text.replace("[stt]\n", "[stt]\n" + "".join(f"{k} = {v}\n"
                                                             for k, v in arrays.items()), 1)
    write_text_atomic(out, text)
    if log_path is not None:
        write_json_atomic(log_path, [dataclasses.asdict(t) for t in trials])
    for c, m in final.metrics.items():
        click.echo(f"{c:10s} MOTA {m['mota']:.4f}  S-MOTA {m['s_mota']:.4f}", err=True)
    click.echo(f"objective {final.objective:.4f} -> {out}", err=True)
