"""End-to-end pipelines built from the library's stages: simulate → track → evaluate → report.

Used by ``sttrack demo`` and ``sttrack experiment``. Every stage reads and writes the files of
DESIGN §2, so each result can be inspected or re-run alone. A run folder is built under a temporary
name next to its target and renamed at the end: a crash never leaves a half-written run behind.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import shutil
import sys
import time
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sttrack.errors import InputError

RUN_MARKER = ".sttrack-run"
"""File that marks a folder as written by a pipeline (so it may be replaced by the next run)."""

_STAGING: list[Path] = []  # staging folders of the runs in progress (see abort_on_sigterm)


def abort_on_sigterm(signum: int, frame: object) -> None:
    """SIGTERM handler of long runs: removes the staging folders and exits with status 130.

    It does not raise KeyboardInterrupt to unwind: an exception raised asynchronously can land in
    a finalizer (and be ignored) or between a lock's acquire and its ``with`` block, so a stop
    request was occasionally lost or hung the run. Worker processes are stopped first, so none
    writes into a removed folder.
    """
    if multiprocessing.parent_process() is not None:  # a worker (it inherited the handler)
        os._exit(130)
    for child in multiprocessing.active_children():
        child.terminate()
    for tmp in list(_STAGING):
        shutil.rmtree(tmp, ignore_errors=True)
    os.write(2, b"\nsttrack: aborted\n")
    os._exit(130)


def _new_staging_folder(out: Path) -> Path:
    """Creates an empty, private staging folder beside ``out``, registered for the SIGTERM handler.

    The name is registered in ``_STAGING`` *before* the folder is created (removing an absent
    folder is harmless), so a SIGTERM arriving at any point never leaves a staging folder behind
    (with ``tempfile.mkdtemp`` first, a signal between it and the registration did).
    """
    while True:
        tmp = out.parent / f".{out.name}.{os.urandom(6).hex()}"
        _STAGING.append(tmp)
        try:
            tmp.mkdir(mode=0o700)  # as mkdtemp
            return tmp
        except FileExistsError:
            _STAGING.remove(tmp)


@contextmanager
def staged_output(out: Path, replace_previous_run: bool) -> Iterator[Path]:
    """Yields a temporary folder beside ``out`` that becomes ``out`` when the block succeeds.

    Args:
        out: final folder; it must be absent or empty, unless ``replace_previous_run`` and it holds
            a previous run's marker, in which case it is replaced.
        replace_previous_run: allow replacing an earlier run of the same pipeline.
    """
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise InputError("output exists and is not a folder", path=out)
        previous = (out / RUN_MARKER).exists()
        if any(out.iterdir()) and not (replace_previous_run and previous):
            raise InputError("output folder exists and is not empty; choose a new one or remove it",
                             path=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_staging_folder(out)
    try:
        yield tmp
        (tmp / RUN_MARKER).write_text("written by sttrack\n")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        _STAGING.remove(tmp)


@dataclasses.dataclass
class TrackerRun:
    """What one tracker produced on a dataset folder.

    Attributes:
        name: registered tracker name.
        tracks_dir: the tracks folder.
        result: the evaluation JSON dict (DESIGN §4).
        stats: the ``--stats`` dict (frames, step_ms_p50, step_ms_p99).
        seconds: wall time of tracking plus evaluation.
    """

    name: str
    tracks_dir: Path
    result: dict[str, Any]
    stats: dict[str, Any]
    seconds: float


def track_and_evaluate(
    data_dir: Path,
    out_dir: Path,
    trackers: Sequence[str],
    *,
    workers: int = 1,
    level: int = 2,
    checkpoint: Path | None = None,
    configs: dict[str, Path] | None = None,
    label: dict[str, str] | None = None,
    progress: bool = True,
) -> list[TrackerRun]:
    """Runs each tracker over a dataset folder and evaluates its tracks.

    Writes ``out_dir/tracks/<label>/``, ``out_dir/eval/<label>.json`` and
    ``out_dir/eval/<label>.stats.json``.

    Args:
        data_dir: labelled dataset folder.
        out_dir: where to write.
        trackers: registered tracker names.
        workers: processes for tracking and evaluation.
        level: difficulty level of the evaluation.
        checkpoint: STT checkpoint (default: the shipped one).
        configs: optional TOML config per tracker name.
        label: optional display/output name per tracker name (e.g. for ablations).
        progress: show progress bars.
    """
    from sttrack.commands._common import write_json_atomic
    from sttrack.metrics import evaluate_folder
    from sttrack.tracking.base import track_folder

    runs = []
    for name in trackers:
        shown = (label or {}).get(name, name)
        start = time.perf_counter()
        tracks_dir = out_dir / "tracks" / shown
        if progress:
            print(f"[{shown}] tracking {data_dir}", file=sys.stderr)
        stats = track_folder(
            Path(data_dir), tracks_dir, name,
            config_path=(configs or {}).get(name),
            checkpoint=checkpoint if name == "stt" else None,
            workers=workers, progress=progress,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = evaluate_folder(data_dir, tracks_dir, level=level, workers=workers,
                                     progress=progress).to_json()
        seconds = time.perf_counter() - start
        write_json_atomic(out_dir / "eval" / f"{shown}.json", result)
        write_json_atomic(out_dir / "eval" / f"{shown}.stats.json", stats)
        runs.append(TrackerRun(shown, tracks_dir, result, stats, seconds))
    return runs


def load_json(path: Path) -> dict[str, Any]:
    """Reads a JSON file written by a pipeline."""
    with Path(path).open() as f:
        data: dict[str, Any] = json.load(f)
    return data
