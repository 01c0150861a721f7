"""Pinned accuracy figures: compute them, compare them with the pins, re-pin.

The default suite pins the deterministic accuracy of every tracker on one small seeded split
(``tests/test_pinned_accuracy.py``). Simulation, tracking and evaluation are deterministic (same
seed, same bytes), so any change to a figure is a change of behaviour: either a bug (the test
fails, as it should) or an intended change of the world, a tracker's configuration or the shipped
checkpoint, after which the pins are recomputed with::

    .venv/bin/python -m tests.pinned            # prints the figures and how they differ
    .venv/bin/python -m tests.pinned --write    # rewrites tests/pinned_accuracy.json

and the re-pin is committed alone, its message naming the commit that moved the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

PINS_PATH = Path(__file__).with_name("pinned_accuracy.json")

SPLIT = {"scenes": 2, "frames": 100, "seed": 42, "detector": "strong"}
"""The pinned split: 2 x 100 frames of the strong profile, seed 42 (a validation seed)."""

TRACKERS = ("kf", "state-head", "stt")
PERTURBED = "kf-perturbed"
"""The kf tracks of the split made hard for the evaluator (see :func:`perturbed_tracks`)."""
PINNED_RUNS = (*TRACKERS, PERTURBED)
CLASSES = ("vehicle", "pedestrian", "cyclist")

ABS_TOL = 1e-9
"""Float noise only: every pinned figure is a deterministic function of the seed."""

MOTP_ABS_TOL = 1e-6
"""The MOTP_S figures' tolerance: they average STT's float32 states, whose last bits depend on the
CPU's SIMD kernels in torch (an AVX2 AMD EPYC moved the stt MOTP figures by up to 1.3e-8 from the
AVX-512 Intel Xeon they were pinned on, with every count, MOTA and cutoff equal). Those keep
ABS_TOL, and every planted bug of docs/testing.md moves one of them."""

FIGURES = ("num_objects_gt", "mota", "s_mota", "fp", "miss", "mismatch", "motp_vel", "motp_acc",
           "score_cutoff", "s_mota_score_cutoff")
"""The pinned figures per class; the two best cutoffs see a score compared with > instead of >=
(on the cutoff grid that only shifts the MOTA curve by one cutoff, leaving its maximum alone)."""


def figures_of(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The pinned figures of one evaluation JSON (DESIGN §4), per class present.

    Args:
        result: the dict written by ``sttrack eval --json``.

    Returns:
        ``{class: {figure: value}}`` with the figures of :data:`FIGURES`.
    """
    out: dict[str, dict[str, float]] = {}
    for cls in CLASSES:
        c = result["classes"].get(cls)
        if not c:
            continue
        values = {
            "num_objects_gt": c["num_objects_gt"],
            "mota": c["mota"], "s_mota": c["s_mota"], "fp": c["fp"], "miss": c["miss"],
            "mismatch": c["mismatch"], "score_cutoff": c["score_cutoff"],
            "s_mota_score_cutoff": c["s_mota_score_cutoff"],
            "motp_vel": c["motp_s"]["velocity"]["all"],
            "motp_acc": c["motp_s"]["acceleration"]["all"],
        }
        out[cls] = {k: None if v is None else int(v) if k == "num_objects_gt" else float(v)
                    for k, v in values.items()}
    return out


def perturbed_tracks(tracks: Any) -> Any:
    """A tracks table with the evaluator's rare cases made common.

    Scores are rounded to the cutoff grid (0.01 steps, float32), so many tracks sit exactly on a
    cutoff (``score >= c``, not ``>``); in every other block of 5 frames the ids of each class
    rotate among that frame's tracks, so ids switch between objects that are all present (the
    mismatch and GT-eviction rules of the many-candidate matching).

    Args:
        tracks: a TRACKS-kind :class:`~sttrack.data.io.BoxTable`.

    Returns:
        The perturbed copy.
    """
    import dataclasses

    import numpy as np

    frame = np.unique(tracks.timestamps_micros, return_inverse=True)[1]
    ids = np.asarray(tracks.object_ids, dtype=object).copy()
    for f in np.unique(frame[(frame // 5) % 2 == 1]):
        for t in np.unique(tracks.types[frame == f]):
            rows = np.flatnonzero((frame == f) & (tracks.types == t))
            ids[rows] = np.roll(ids[rows], 1)
    scores = (np.round(tracks.scores.astype(np.float64) * 100) / 100).astype(np.float32)
    return dataclasses.replace(tracks, object_ids=ids, scores=scores)


def compute(work_dir: Path | None = None, checkpoint: Path | None = None,
            trackers: tuple[str, ...] = TRACKERS) -> dict[str, Any]:
    """Simulates the pinned split, tracks it with every tracker, evaluates it.

    Args:
        work_dir: scratch folder (default: a temporary one, removed afterwards).
        checkpoint: STT checkpoint (default: the shipped one).
        trackers: trackers to run.

    Returns:
        ``{"split": SPLIT, "trackers": {tracker: {class: {figure: value}}}}``.
    """
    if work_dir is None:
        with tempfile.TemporaryDirectory(prefix="sttrack-pinned-") as tmp:
            return compute(Path(tmp), checkpoint, trackers)
    from sttrack.data.simulate import simulate_dataset
    from sttrack.pipeline import track_and_evaluate

    data_dir = work_dir / "data"
    simulate_dataset(data_dir, scenes=SPLIT["scenes"], frames=SPLIT["frames"], seed=SPLIT["seed"],
                     detector=SPLIT["detector"], workers=1, progress=False)
    runs = track_and_evaluate(data_dir, work_dir / "run", trackers, workers=1,
                              checkpoint=checkpoint, progress=False)
    figures = {r.name: figures_of(r.result) for r in runs}
    if "kf" in trackers:
        import warnings

        from sttrack.data.io import read_tracks_folder, write_table
        from sttrack.data.schema import TableKind
        from sttrack.metrics import evaluate_folder

        out = work_dir / "run" / "tracks" / PERTURBED
        out.mkdir(parents=True)
        for name, table in read_tracks_folder(work_dir / "run" / "tracks" / "kf").items():
            write_table(out / f"{name}.parquet", TableKind.TRACKS, name, perturbed_tracks(table))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            figures[PERTURBED] = figures_of(
                evaluate_folder(data_dir, out, level=2, workers=1, progress=False).to_json())
    return {"split": dict(SPLIT), "trackers": figures}


E2E_SPLIT = {"scenes": 1, "frames": 40, "seed": 7, "detector": "strong"}
"""The split of ``tests/tracking/test_end_to_end.py`` (``sttrack track`` and ``sttrack eval``)."""

DEMO_ARGS = ("--scenes", "1", "--frames", "40", "--workers", "1", "--trackers", "kf,state-head")
"""The ``sttrack demo`` run of ``tests/test_demo.py`` (the demo's own seed)."""


def run_cli_split(work_dir: Path, tracker: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``sttrack track`` then ``sttrack eval`` of one tracker on the :data:`E2E_SPLIT` folder.

    The folder is simulated into ``work_dir/sim`` on first use.

    Returns:
        The evaluation JSON and the ``--stats`` JSON.
    """
    data = work_dir / "sim"
    if not data.exists():
        from sttrack.data.simulate import simulate_dataset

        simulate_dataset(data, scenes=E2E_SPLIT["scenes"], frames=E2E_SPLIT["frames"],
                         seed=E2E_SPLIT["seed"], detector=E2E_SPLIT["detector"], progress=False)
    return track_and_eval(data, work_dir, tracker)


def track_and_eval(data: Path, work_dir: Path, tracker: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``sttrack track`` then ``sttrack eval`` of one tracker on a dataset folder.

    Returns:
        The evaluation JSON and the ``--stats`` JSON (files written under ``work_dir``).
    """
    import warnings

    from sttrack.cli import main as cli

    out = work_dir / f"tracks-{tracker}"
    stats = work_dir / f"stats-{tracker}.json"
    cli(["track", "--data", str(data), "--tracker", tracker, "--out", str(out),
         "--stats", str(stats)])
    result = work_dir / f"eval-{tracker}.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli(["eval", "--data", str(data), "--tracks", str(out), "--json", str(result)])
    return json.loads(result.read_text()), json.loads(stats.read_text())


def run_demo(out: Path) -> dict[str, dict[str, Any]]:
    """``sttrack demo --out OUT`` with :data:`DEMO_ARGS`; returns the evaluation JSON per tracker."""
    from sttrack.cli import main as cli

    cli(["demo", "--out", str(out), *DEMO_ARGS])
    return {name: json.loads((out / "eval" / f"{name}.json").read_text())
            for name in ("kf", "state-head")}


def compute_all() -> dict[str, Any]:
    """Every pinned section: the split, the end-to-end CLI run, the demo run."""
    with tempfile.TemporaryDirectory(prefix="sttrack-pinned-") as tmp:
        root = Path(tmp)
        data = compute(root / "split")
        (root / "e2e").mkdir()
        data["end_to_end"] = {"split": dict(E2E_SPLIT), "trackers": {
            name: figures_of(run_cli_split(root / "e2e", name)[0]) for name in ("kf", "state-head")}}
        data["demo"] = {"args": list(DEMO_ARGS), "trackers": {
            name: figures_of(r) for name, r in run_demo(root / "demo").items()}}
    return data


def load_pins() -> dict[str, Any]:
    """The pinned figures (``tests/pinned_accuracy.json``)."""
    pins: dict[str, Any] = json.loads(PINS_PATH.read_text())
    return pins


def differences(got: dict[str, dict[str, float]], want: dict[str, dict[str, float]]) -> list[str]:
    """Every pinned figure that moved, one line each (empty: all equal up to float noise).

    Args:
        got: ``{class: {figure: value}}`` just computed.
        want: the pinned ``{class: {figure: value}}``.
    """
    lines = []
    for cls in sorted(set(got) | set(want)):
        if cls not in got or cls not in want:
            lines.append(f"{cls}: present in {'pins' if cls in want else 'run'} only")
            continue
        for fig in FIGURES:
            a, b = got[cls].get(fig), want[cls].get(fig)
            tol = MOTP_ABS_TOL if fig.startswith("motp_") else ABS_TOL
            if a is None or b is None or not math.isclose(a, b, rel_tol=0.0, abs_tol=tol):
                lines.append(f"{cls}.{fig}: pinned {b!r}, got {a!r}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Recomputes the pinned figures; prints them and their differences, or writes them."""
    parser = argparse.ArgumentParser(prog="python -m tests.pinned", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write", action="store_true", help=f"rewrite {PINS_PATH.name}")
    parser.add_argument("--checkpoint", type=Path, default=None, help="STT checkpoint to use")
    args = parser.parse_args(argv)
    if args.write and args.checkpoint is not None:
        parser.error("--write pins the shipped checkpoint; drop --checkpoint")
    # with --checkpoint (a candidate checkpoint), only the split that runs stt
    data = compute(checkpoint=args.checkpoint) if args.checkpoint is not None else compute_all()
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    print(text, end="")
    if PINS_PATH.exists():
        pins = load_pins()
        for section, got, want in (("split", data, pins), *(
                (key, data[key], pins.get(key, {})) for key in ("end_to_end", "demo") if key in data)):
            for name in sorted(set(got["trackers"]) | set(want.get("trackers", {}))):
                for line in differences(got["trackers"].get(name, {}),
                                        want.get("trackers", {}).get(name, {})):
                    print(f"{section} {name}: {line}", file=sys.stderr)
    if args.write:
        tmp = PINS_PATH.with_name(f".{PINS_PATH.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(PINS_PATH)
        print(f"wrote {PINS_PATH}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
