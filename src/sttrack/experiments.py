"""The paper's experiments (§IV, Tables I–III) on the simulated benchmark, as data plus one runner.

An experiment is a set of tables. Each table is made of **runs** (one tracker with one checkpoint
on one validation split, tracked and evaluated by :func:`sttrack.pipeline.track_and_evaluate`),
and the STT runs of Table III need **trainings** (one checkpoint per ablation, trained by
:func:`sttrack.training.loop.train` exactly as ``sttrack train`` would). Everything that a table
needs is described by frozen specs (:class:`SplitSpec`, :class:`TrainingSpec`, :class:`RunSpec`)
derived from one :class:`ExperimentConfig`; :func:`plan` turns a list of tables into the unique
splits, trainings and runs they need, so ``all`` simulates, trains and tracks each thing once:

- Table I (association) and Table II (MOTP_S): ``kf``, ``state-head`` and ``stt`` (the shipped
  checkpoint, or ``--checkpoint``) on the strong validation split.
- Robustness (``robustness``, ours, not the paper's): ``kf`` and ``stt`` (the Tables I/II
  checkpoint) on the strong validation split, on copies of it with one thing changed
  (:mod:`sttrack.perturbations`: the ego frame turned by each of ``robustness_yaw_deg``, no
  appearance features, no detector motion, ``robustness_drop_percent`` % of the frames dropped),
  and on the weak validation split; MOTA / S-MOTA / MOTP_vel / MOTP_acc per class
  (:func:`robustness_table`) and the issue-12 yaw checks (:func:`robustness_checks`). The copies
  are derived splits (``OUT/data/val-strong-<variant>``), not new simulations.
- Table III (ablations), every STT checkpoint trained with the same budget
  (``train_steps`` x ``train_batch``) so that the rows compare settings, not budgets:
  joint optimisation N / Y at T = 10; track length T = 3, 5, 10, 20 (joint); KF and STT on the
  weak and on the strong detector profile (STT trained on the training split of its profile).
  Rows sharing a setting share a run (T = 10 joint strong appears three times, once trained).

Data: the validation splits use ``val_seed`` (1..999, never used for training or tuning); the
strong and weak validation splits are the same worlds (same seed) seen by the two detector
profiles, and likewise the training splits (``train_seed`` >= 1000). Simulated training data and
its per-segment sample cache are shared by all trainings of a profile (the cache is keyed by the
sample settings, so the T ablations add their own entries).

Determinism: the same config gives the same bytes in every table and eval JSON. ``train_threads``
is part of that config: torch's CPU reductions (hence the weights' last bits, and possibly a
rounded table cell) depend on the thread count.

Output folder (built under a temporary name and renamed at the end, see
:func:`sttrack.pipeline.staged_output`)::

    OUT/experiment.toml        the ExperimentConfig of the run
    OUT/train-ablation.toml    the TrainConfig overrides of every ablation training
    OUT/commands.sh            the equivalent sttrack commands, stage by stage
    OUT/data/<split>/          simulated dataset folders
    OUT/checkpoints/<key>.pt   ablation checkpoints (+ <key>.json training summary, <key>.tb)
    OUT/tracks/<run>/  OUT/eval/<run>.json  OUT/eval/<run>.stats.json
    OUT/table1.md  table2.md  table3.md  (Markdown; .txt: terminal layout)
    OUT/results.json           every eval result, run time, training summary and trend check
    OUT/report.md              the tables, the checks, the run times and the commands
"""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from sttrack.errors import InputError
from sttrack.types import FrozenConfig

TABLES: tuple[str, ...] = ("table1", "table2", "table3")
"""The paper's tables; ``all`` expands to these."""
EXPERIMENTS: tuple[str, ...] = (*TABLES, "robustness")
"""Experiment names accepted by :func:`run_experiment` (``robustness`` only by name: it is
ours, not the paper's, and as long as Tables I and II together)."""
ROBUSTNESS_CLASSES: tuple[str, ...] = ("vehicle", "pedestrian")
ROBUSTNESS_TITLE = ("Robustness: STT vs KF on changed inputs (LEVEL_2; MOTA, S-MOTA %; MOTP_vel "
                    "m/s, MOTP_acc m/s², all speeds)")

PROFILES: tuple[str, ...] = ("strong", "weak")
DETECTOR_TITLES = {"strong": "strong (SWFormer-like)", "weak": "weak (pillar-like)"}

VAL_SEED_RANGE = (1, 999)
"""Evaluation seeds; training seeds are >= :data:`MIN_TRAIN_SEED` (project rule)."""
MIN_TRAIN_SEED = 1000

ABLATION_LENGTHS: tuple[int, ...] = (3, 5, 10, 20)
"""Track lengths T of Table III's temporal-modelling block."""

CLASSES_III: tuple[str, ...] = ("vehicle", "pedestrian")

# The paper's Table III (WOD val, LEVEL_2, %): (block, tracker, detector, T, joint) ->
# (vehicle MOTA, vehicle S-MOTA, pedestrian MOTA, pedestrian S-MOTA). Shown for reference only.
PAPER_TABLE_III: dict[tuple[str, str, str, int | None, bool | None],
                      tuple[float, float, float, float]] = {
    ("joint", "stt", "strong", 10, False): (56.4, 30.9, 55.9, 13.1),
    ("joint", "stt", "strong", 10, True): (58.2, 48.0, 59.9, 55.2),
    ("length", "stt", "strong", 3, True): (58.1, 37.7, 59.9, 52.9),
    ("length", "stt", "strong", 5, True): (58.2, 40.4, 60.0, 54.1),
    ("length", "stt", "strong", 10, True): (58.2, 48.0, 59.9, 55.2),
    ("length", "stt", "strong", 20, True): (58.2, 49.2, 60.0, 55.4),
    ("detector", "kf", "weak", None, None): (55.7, 34.0, 57.1, 39.8),
    ("detector", "stt", "weak", 10, True): (57.1, 46.3, 57.4, 52.1),
    ("detector", "kf", "strong", None, None): (56.5, 34.6, 59.7, 41.8),
    ("detector", "stt", "strong", 10, True): (58.2, 48.0, 59.9, 55.2),
}

BLOCK_TITLES = {
    "joint": "Joint optimisation of association and state estimation",
    "length": "Long-term temporal modelling",
    "detector": "Tracking performance with different detectors",
}
BLOCK_SHORT_TITLES = {"joint": "joint optimisation", "length": "track length",
                      "detector": "detectors"}
"""Block titles of the terminal layout (short, so that the first column stays narrow)."""


# ---------------------------------------------------------------------------------------------
# Configuration and specs


@dataclasses.dataclass(frozen=True)
class ExperimentConfig(FrozenConfig):
    """Everything an experiment run depends on (TOML: top-level keys; ``--config``).

    Attributes:
        val_scenes: segments of each validation split (the issue's targets ask for >= 50).
        val_frames: frames per validation segment (10 Hz; WOD: 200).
        val_seed: simulation seed of the validation splits, in 1..999.
        train_scenes: segments of each training split of the ablations.
        train_frames: frames per training segment.
        train_seed: simulation seed of the training splits (>= 1000) and seed of the trainings.
        train_steps: optimizer steps of every ablation training (the same budget for every row).
        train_batch: batch size of the ablation trainings.
        warmup_fraction: share of ``train_steps`` used for learning-rate warm-up.
        train_config: optional TrainConfig TOML that the ablation settings start from ("": the
            library defaults); steps, batch, warm-up, seed, T and joint are then overridden.
        checkpoint: STT checkpoint of Tables I and II: "" the shipped one, "ablation" the
            experiment's own T = 10 joint strong checkpoint, else a file path.
        kf_config: tracker TOML for ``kf`` and ``state-head`` ("": the shipped, tuned one).
        level: difficulty level of the evaluation (paper: 2).
        workers: processes for simulation, tracking and evaluation.
        train_threads: torch threads of each training (1: a second OpenMP thread on a shared
            2-core machine made training 25x slower when another process took a core).
        keep_cache: keep the training sample caches (``OUT/cache``, large) after training.
        robustness_yaw_deg: ego-yaw rotations of the robustness experiment (degrees).
        robustness_drop_percent: share of frames dropped in its dropped-frames copy (%).
    """

    val_scenes: int = 50
    val_frames: int = 200
    val_seed: int = 7
    train_scenes: int = 40
    train_frames: int = 200
    train_seed: int = 1000
    train_steps: int = 300
    train_batch: int = 256
    warmup_fraction: float = 0.1
    train_config: str = ""
    checkpoint: str = ""
    kf_config: str = ""
    level: int = 2
    workers: int = 2
    train_threads: int = 1
    keep_cache: bool = False
    robustness_yaw_deg: tuple[float, ...] = (35.0, -120.0)
    robustness_drop_percent: float = 10.0

    def __post_init__(self) -> None:
        lo, hi = VAL_SEED_RANGE
        if not lo <= self.val_seed <= hi:
            raise ValueError(f"val_seed must be in {lo}..{hi} (evaluation seeds), got "
                             f"{self.val_seed}")
        if self.train_seed < MIN_TRAIN_SEED:
            raise ValueError(f"train_seed must be >= {MIN_TRAIN_SEED} (training seeds never "
                             f"overlap evaluation seeds), got {self.train_seed}")
        for name in ("val_scenes", "val_frames", "train_scenes", "train_frames", "train_steps",
                     "train_batch", "workers", "train_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.train_frames < 2 or self.val_frames < 2:
            raise ValueError("segments need at least 2 frames")
        if not 0.0 <= self.warmup_fraction < 1.0:
            raise ValueError("warmup_fraction must be in [0, 1)")
        if self.level not in (1, 2):
            raise ValueError("level must be 1 or 2")
        if not all(math.isfinite(a) and -360.0 < a < 360.0 and a != 0.0
                   for a in self.robustness_yaw_deg):
            raise ValueError("robustness_yaw_deg values must be non-zero, in (-360, 360)")
        if not 0.0 < self.robustness_drop_percent < 100.0:
            raise ValueError("robustness_drop_percent must be in (0, 100)")


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    """A simulated dataset split.

    Attributes:
        key: folder name under ``OUT/data`` (``val-strong``, ``train-weak``, ...).
        scenes: number of segments.
        frames: frames per segment.
        seed: simulation seed.
        detector: detector profile.
        source: for a derived split, the key of the split it is copied from ("": simulated).
        variant: for a derived split, the :func:`sttrack.perturbations.variant` applied.
    """

    key: str
    scenes: int
    frames: int
    seed: int
    detector: str
    source: str = ""
    variant: str = ""


@dataclasses.dataclass(frozen=True)
class TrainingSpec:
    """One STT ablation training.

    Attributes:
        key: checkpoint name under ``OUT/checkpoints`` (``stt-t10``, ``stt-t10-nojoint``, ...).
        track_length: history length T.
        joint: joint association + state training (False: ``--no-joint``).
        detector: profile of the training split.
    """

    key: str
    track_length: int
    joint: bool
    detector: str

    @property
    def split(self) -> str:
        """Key of the training split."""
        return f"train-{self.detector}"


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One tracker on one validation split.

    Attributes:
        label: output name (``OUT/tracks/<label>``, ``OUT/eval/<label>.json``, table row name).
        tracker: registered tracker name.
        detector: profile of the validation split.
        training: key of the ablation checkpoint (stt only; None: the Tables I/II checkpoint).
        variant: the derived copy of the validation split it runs on ("": the split itself).
    """

    label: str
    tracker: str
    detector: str = "strong"
    training: str | None = None
    variant: str = ""

    @property
    def split(self) -> str:
        """Key of the validation split."""
        return f"val-{self.detector}" + (f"-{self.variant}" if self.variant else "")


@dataclasses.dataclass(frozen=True)
class Condition:
    """One block of the robustness table: a validation split as the trackers see it.

    Attributes:
        key: short name (``plain``, ``yaw+35``, ``noapp``, ``nomotion``, ``drop10``, ``weak``).
        title: the row title.
        detector: detector profile of the split.
        variant: the derived copy ("": the simulated split itself).
    """

    key: str
    title: str
    detector: str
    variant: str

    def label(self, tracker: str) -> str:
        """Run label of a tracker under this condition: ``<tracker>-<key>``.

        The plain runs are Table I's (``kf``, ``stt``) and the weak KF run is Table III's
        (``kf-weak``), so ``robustness`` with other tables runs each of them once.
        """
        if self.key == "plain":
            return tracker
        return f"{tracker}-{self.key}"


def robustness_conditions(config: ExperimentConfig) -> tuple[Condition, ...]:
    """The robustness experiment's conditions, in table order."""
    yaws = tuple(Condition(f"yaw{a:+g}", f"ego yaw {a:+g}°", "strong", f"yaw{a:+g}")
                 for a in config.robustness_yaw_deg)
    pct = f"{config.robustness_drop_percent:g}"
    return (Condition("plain", "plain (strong detector)", "strong", ""), *yaws,
            Condition("noapp", "no appearance features", "strong", "noapp"),
            Condition("nomotion", "no detector motion", "strong", "nomotion"),
            Condition(f"drop{pct}", f"{pct} % of frames dropped", "strong", f"drop{pct}"),
            Condition("weak", "weak detector", "weak", ""))


@dataclasses.dataclass(frozen=True)
class TableIIIRow:
    """One row of Table III.

    Attributes:
        block: ``joint``, ``length`` or ``detector``.
        run: label of the run that fills the row.
        tracker: ``kf`` or ``stt``.
        detector: detector profile.
        track_length: T (None for KF).
        joint: joint optimisation (None for KF).
    """

    block: str
    run: str
    tracker: str
    detector: str
    track_length: int | None
    joint: bool | None

    @property
    def paper(self) -> tuple[float, float, float, float] | None:
        """The paper's numbers for this row (vehicle MOTA, S-MOTA, pedestrian MOTA, S-MOTA)."""
        return PAPER_TABLE_III.get((self.block, self.tracker, self.detector, self.track_length,
                                    self.joint))


def training_key(track_length: int, joint: bool, detector: str) -> str:
    """Checkpoint / run name of an ablation: ``stt-t10``, ``stt-t10-nojoint``, ``stt-t10-weak``."""
    key = f"stt-t{track_length}"
    if not joint:
        key += "-nojoint"
    if detector != "strong":
        key += f"-{detector}"
    return key


def _stt_row(block: str, track_length: int, joint: bool, detector: str) -> TableIIIRow:
    return TableIIIRow(block, training_key(track_length, joint, detector), "stt", detector,
                       track_length, joint)


TABLE_III_ROWS: tuple[TableIIIRow, ...] = (
    _stt_row("joint", 10, False, "strong"),
    _stt_row("joint", 10, True, "strong"),
    *(_stt_row("length", t, True, "strong") for t in ABLATION_LENGTHS),
    TableIIIRow("detector", "kf-weak", "kf", "weak", None, None),
    _stt_row("detector", 10, True, "weak"),
    TableIIIRow("detector", "kf", "kf", "strong", None, None),
    _stt_row("detector", 10, True, "strong"),
)
"""Table III of the paper, row by row (same order and blocks)."""

TABLE_I_RUNS: tuple[RunSpec, ...] = (
    RunSpec("kf", "kf"), RunSpec("state-head", "state-head"), RunSpec("stt", "stt"))
"""Runs of Tables I and II (the strong validation split)."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """What a set of tables needs, each thing once.

    Attributes:
        tables: the tables, in canonical order.
        splits: simulated splits, validation first.
        trainings: ablation trainings.
        runs: tracker runs, in execution order.
    """

    tables: tuple[str, ...]
    splits: tuple[SplitSpec, ...]
    trainings: tuple[TrainingSpec, ...]
    runs: tuple[RunSpec, ...]


def expand_tables(names: Sequence[str]) -> tuple[str, ...]:
    """Canonical, de-duplicated table list; ``all`` means every table.

    Raises:
        InputError: an unknown name.
    """
    wanted: set[str] = set()
    for name in names:
        if name == "all":
            wanted.update(TABLES)
        elif name in EXPERIMENTS:
            wanted.add(name)
        else:
            raise InputError(f"unknown experiment {name!r}; choose from "
                             f"{', '.join(EXPERIMENTS)} or all")
    if not wanted:
        raise InputError("no experiment given; choose from table1, table2, table3, robustness "
                         "or all")
    return tuple(t for t in EXPERIMENTS if t in wanted)


def plan(tables: Sequence[str], config: ExperimentConfig) -> Plan:
    """The splits, trainings and runs that the tables need (see the module docstring).

    Args:
        tables: table names (``all`` allowed).
        config: the experiment settings.
    """
    tables = expand_tables(tables)
    runs: dict[str, RunSpec] = {}
    trainings: dict[str, TrainingSpec] = {}
    if "table1" in tables or "table2" in tables:
        for run in TABLE_I_RUNS:
            runs[run.label] = run
        if config.checkpoint == "ablation":
            key = training_key(10, True, "strong")
            trainings[key] = TrainingSpec(key, 10, True, "strong")
            runs["stt"] = RunSpec("stt", "stt", "strong", key)
    if "table3" in tables:
        for row in TABLE_III_ROWS:
            if row.tracker == "stt":
                assert row.track_length is not None and row.joint is not None
                trainings[row.run] = TrainingSpec(row.run, row.track_length, row.joint,
                                                  row.detector)
                runs.setdefault(row.run, RunSpec(row.run, "stt", row.detector, row.run))
            else:
                runs.setdefault(row.run, RunSpec(row.run, row.tracker, row.detector))
    if "robustness" in tables:
        stt_training = None
        if config.checkpoint == "ablation":
            stt_training = training_key(10, True, "strong")
            trainings[stt_training] = TrainingSpec(stt_training, 10, True, "strong")
        for cond in robustness_conditions(config):
            for tracker in ("kf", "stt"):
                label = cond.label(tracker)
                runs.setdefault(label, RunSpec(label, tracker, cond.detector,
                                               stt_training if tracker == "stt" else None,
                                               cond.variant))
    profiles_val = [p for p in PROFILES if any(r.detector == p for r in runs.values())]
    profiles_train = [p for p in PROFILES if any(t.detector == p for t in trainings.values())]
    splits = [SplitSpec(f"val-{p}", config.val_scenes, config.val_frames, config.val_seed, p)
              for p in profiles_val]
    variants = dict.fromkeys((r.detector, r.variant) for r in runs.values() if r.variant)
    splits += [SplitSpec(f"val-{d}-{v}", config.val_scenes, config.val_frames, config.val_seed,
                         d, source=f"val-{d}", variant=v) for d, v in variants]
    splits += [SplitSpec(f"train-{p}", config.train_scenes, config.train_frames,
                         config.train_seed, p) for p in profiles_train]
    # Trainings in a fixed order: T ascending, joint before no-joint, strong before weak.
    order = sorted(trainings.values(), key=lambda t: (PROFILES.index(t.detector), t.track_length,
                                                      not t.joint))
    return Plan(tables, tuple(splits), tuple(order), tuple(runs.values()))


def ablation_train_overrides(config: ExperimentConfig) -> dict[str, Any]:
    """The TrainConfig keys every ablation training sets (besides T and joint)."""
    return {
        "steps": config.train_steps,
        "batch_size": config.train_batch,
        "warmup_steps": max(1, int(round(config.warmup_fraction * config.train_steps))),
        "seed": config.train_seed,
        "val_every": 0,
        "checkpoint_every": 0,
        "threads": config.train_threads,
    }


def train_config_for(spec: TrainingSpec, config: ExperimentConfig) -> Any:
    """The :class:`~sttrack.training.loop.TrainConfig` of one ablation.

    Equal to what ``sttrack train --config train-ablation.toml --track-length T [--no-joint]``
    builds (``OUT/commands.sh``).
    """
    from sttrack.training.loop import TrainConfig

    base = (TrainConfig.from_toml(config.train_config) if config.train_config else TrainConfig())
    base = base.replace(**ablation_train_overrides(config))
    base = base.replace(samples=base.samples.replace(track_length=spec.track_length))
    return base.replace(joint=spec.joint)


# ---------------------------------------------------------------------------------------------
# Table III and the trend checks


def table_iii(results: Mapping[str, Mapping[str, Any]], fmt: str = "markdown",
              rows: Sequence[TableIIIRow] = TABLE_III_ROWS, paper: bool = False) -> str:
    """The paper's Table III: MOTA and S-MOTA (%) per class for every ablation row.

    Args:
        results: run label -> eval JSON dict (DESIGN §4); rows whose run is missing show ``-``.
        fmt: ``"markdown"`` or ``"text"``.
        rows: the rows (default: the paper's).
        paper: add the paper's numbers in parentheses after each value.

    Returns:
        The table, newline-terminated; the best value of each column is marked within each
        block, as in the paper.
    """
    from sttrack.report.tables import best_rows, fmt_number, metric_value, render_table, round_shown

    md = fmt == "markdown"
    keys = [(cls, m) for cls in CLASSES_III for m in ("mota", "s_mota")]
    headers = ["Tracker", "Detector", "Track length", "Joint"] + [
        (f"{cls.capitalize()} " if md else "") + ("MOTA↑" if m == "mota" else "S-MOTA↑")
        for cls, m in keys]
    cells: list[list[str]] = []
    best: list[set[int]] = [set() for _ in headers]
    block_rows: dict[str, list[int]] = {}
    values: list[list[float | None]] = []
    for row in rows:
        if row.block not in block_rows:
            block_rows[row.block] = []
            title = (f"**{BLOCK_TITLES.get(row.block, row.block)}**" if md
                     else f"-- {BLOCK_SHORT_TITLES.get(row.block, row.block)}")
            cells.append([title] + [""] * (len(headers) - 1))
            values.append([None] * len(keys))
        result = results.get(row.run)
        vals = [None if result is None or (v := metric_value(result, row.run, cls, m)) is None
                else 100.0 * v for cls, m in keys]
        line = ["KF" if row.tracker == "kf" else "STT", DETECTOR_TITLES.get(row.detector,
                                                                           row.detector),
                "N/A" if row.track_length is None else str(row.track_length),
                "N/A" if row.joint is None else ("Y" if row.joint else "N")]
        ref = row.paper
        for j, v in enumerate(vals):
            text = fmt_number(v, 1)
            if paper and ref is not None:
                text += f" ({ref[j]:.1f})"
            line.append(text)
        block_rows[row.block].append(len(cells))
        cells.append(line)
        values.append(vals)
    for idx in block_rows.values():
        for j in range(len(keys)):
            col = [round_shown(values[i][j], 1) for i in idx]
            best[4 + j] |= {idx[i] for i in best_rows(col, higher_is_better=True)}
    groups = [(f" {c.capitalize()} (%) ", 2) for c in CLASSES_III]
    return str(render_table(groups, headers, cells, best, "markdown" if md else "text",
                       n_label_columns=4))


ROBUSTNESS_METRICS: tuple[tuple[str, tuple[str, ...], bool, int], ...] = (
    ("MOTA↑", ("mota",), True, 1), ("S-MOTA↑", ("s_mota",), True, 1),
    ("MOTP_vel↓", ("motp_s", "velocity", "all"), False, 3),
    ("MOTP_acc↓", ("motp_s", "acceleration", "all"), False, 3))
"""Columns of the robustness table per class: header, result keys, higher is better, decimals
(MOTA, S-MOTA in %; MOTP_S in m/s and m/s²)."""


def robustness_table(results: Mapping[str, Mapping[str, Any]], conditions: Sequence[Condition],
                     fmt: str = "markdown") -> str:
    """STT vs KF under each condition: MOTA, S-MOTA (%), MOTP_vel, MOTP_acc (all) per class.

    Args:
        results: run label -> eval JSON dict; runs that are missing show ``-``.
        conditions: the table's blocks (:func:`robustness_conditions`).
        fmt: ``"markdown"`` or ``"text"``.

    Returns:
        The table, newline-terminated; the better tracker of each block is marked per column.
    """
    from sttrack.report.tables import best_rows, fmt_number, metric_value, render_table, round_shown

    md = fmt == "markdown"
    keys = [(cls, m) for cls in ROBUSTNESS_CLASSES for m in ROBUSTNESS_METRICS]
    headers = ["Condition", "Tracker"] + [(f"{cls.capitalize()} " if md else "") + m[0]
                                          for cls, m in keys]
    cells: list[list[str]] = []
    best: list[set[int]] = [set() for _ in headers]
    for cond in conditions:
        rows: list[int] = []
        values: list[list[float | None]] = []
        for tracker in ("kf", "stt"):
            run = cond.label(tracker)
            result = results.get(run)
            vals: list[float | None] = []
            for cls, (_, path, _, _) in keys:
                v = None if result is None else metric_value(result, run, cls, *path)
                vals.append(None if v is None else (100.0 * v if len(path) == 1 else v))
            line = [cond.title if tracker == "kf" else "", "KF" if tracker == "kf" else "STT"]
            line += [fmt_number(v, m[3]) for v, (_, m) in zip(vals, keys, strict=True)]
            rows.append(len(cells))
            cells.append(line)
            values.append(vals)
        for j, (_, m) in enumerate(keys):
            col = [round_shown(v[j], m[3]) for v in values]
            best[2 + j] |= {rows[i] for i in best_rows(col, higher_is_better=m[2])}
    groups = [(f" {c.capitalize()} ", len(ROBUSTNESS_METRICS)) for c in ROBUSTNESS_CLASSES]
    return str(render_table(groups, headers, cells, best, "markdown" if md else "text",
                            n_label_columns=2))


YAW_TOLERANCE_POINTS = 1.5
"""Issue 12: every STT MOTA and S-MOTA of a yaw-rotated copy within this of the plain split."""
YAW_MIN_SMOTA_GAIN_POINTS = 5.0
"""Issue 12: STT's S-MOTA on a yaw-rotated copy at least this above the KF's."""


def robustness_checks(results: Mapping[str, Mapping[str, Any]],
                      conditions: Sequence[Condition]) -> list[Check]:
    """Issue 12's yaw targets on the robustness runs, per class and rotation.

    Args:
        results: run label -> eval JSON dict.
        conditions: the robustness conditions (those with a ``yaw`` variant are checked).

    Returns:
        Per rotated copy and class: the KF's MOTA and S-MOTA unchanged (it is exactly
        invariant), STT's within :data:`YAW_TOLERANCE_POINTS` of the plain split, and STT's
        S-MOTA >= KF's + :data:`YAW_MIN_SMOTA_GAIN_POINTS`.
    """
    checks: list[Check] = []
    for cond in conditions:
        if not cond.variant.startswith("yaw"):
            continue
        kf, stt = cond.label("kf"), cond.label("stt")
        for cls in ROBUSTNESS_CLASSES:
            checks.append(_check(
                f"{cls}, {cond.title}: KF MOTA and S-MOTA unchanged",
                [_pct(results, kf, cls, "mota"), _pct(results, "kf", cls, "mota"),
                 _pct(results, kf, cls, "s_mota"), _pct(results, "kf", cls, "s_mota")],
                lambda a, b, c, d: a == b and c == d,
                lambda a, b, c, d: f"MOTA {a:.2f} vs {b:.2f}, S-MOTA {c:.2f} vs {d:.2f}"))
            checks.append(_check(
                f"{cls}, {cond.title}: STT MOTA and S-MOTA within "
                f"{YAW_TOLERANCE_POINTS:g} points of the plain split",
                [_pct(results, stt, cls, "mota"), _pct(results, "stt", cls, "mota"),
                 _pct(results, stt, cls, "s_mota"), _pct(results, "stt", cls, "s_mota")],
                lambda a, b, c, d: (abs(a - b) <= YAW_TOLERANCE_POINTS
                                    and abs(c - d) <= YAW_TOLERANCE_POINTS),
                lambda a, b, c, d: f"MOTA {a:.1f} vs {b:.1f}, S-MOTA {c:.1f} vs {d:.1f}"))
            checks.append(_check(
                f"{cls}, {cond.title}: STT S-MOTA >= KF + {YAW_MIN_SMOTA_GAIN_POINTS:g}",
                [_pct(results, stt, cls, "s_mota"), _pct(results, kf, cls, "s_mota")],
                lambda a, b: a >= b + YAW_MIN_SMOTA_GAIN_POINTS,
                lambda a, b: f"{a:.1f} vs {b:.1f} ({a - b:+.1f})"))
    return checks


@dataclasses.dataclass(frozen=True)
class Check:
    """One of the issue's targets or the paper's trends, checked on this run's results.

    Attributes:
        name: what is claimed.
        holds: True / False, or None when a result it needs is missing.
        detail: the numbers behind it.
    """

    name: str
    holds: bool | None
    detail: str


def _pct(results: Mapping[str, Any], run: str, cls: str, *keys: str) -> float | None:
    from sttrack.report.tables import metric_value

    if run not in results:
        return None
    v = metric_value(results[run], run, cls, *keys)
    return None if v is None else 100.0 * v


def _raw(results: Mapping[str, Any], run: str, cls: str, *keys: str) -> float | None:
    from sttrack.report.tables import metric_value

    return None if run not in results else metric_value(results[run], run, cls, *keys)


def _check(name: str, values: Sequence[float | None], test: Callable[..., bool],
           detail: Callable[..., str]) -> Check:
    if any(v is None or (isinstance(v, float) and math.isnan(v)) for v in values):
        return Check(name, None, "missing result")
    return Check(name, bool(test(*values)), detail(*values))


def trend_checks(results: Mapping[str, Mapping[str, Any]]) -> list[Check]:
    """The issue's targets (Tables I, II) and the paper's Table III trends on these results.

    Args:
        results: run label -> eval JSON dict, with the labels of :data:`TABLE_I_RUNS` and
            :data:`TABLE_III_ROWS`.

    Returns:
        One :class:`Check` per claim and class; claims whose runs are absent are skipped.
    """
    checks: list[Check] = []
    have = set(results)
    for cls in CLASSES_III:
        if {"kf", "stt"} <= have:
            checks.append(_check(
                f"{cls}: S-MOTA STT >= KF + 10", [_pct(results, "stt", cls, "s_mota"),
                                                  _pct(results, "kf", cls, "s_mota")],
                lambda s, k: s >= k + 10.0, lambda s, k: f"STT {s:.1f} vs KF {k:.1f} "
                                                         f"({s - k:+.1f})"))
            checks.append(_check(
                f"{cls}: MOTA STT >= KF", [_pct(results, "stt", cls, "mota"),
                                           _pct(results, "kf", cls, "mota")],
                lambda s, k: s >= k, lambda s, k: f"STT {s:.1f} vs KF {k:.1f} ({s - k:+.1f})"))
            for state, cut in (("velocity", 0.30), ("acceleration", 0.50)):
                checks.append(_check(
                    f"{cls}: MOTP_{state[:3]} (all) of STT >= {cut:.0%} below KF",
                    [_raw(results, "stt", cls, "motp_s", state, "all"),
                     _raw(results, "kf", cls, "motp_s", state, "all")],
                    lambda s, k, cut=cut: s <= (1.0 - cut) * k,
                    lambda s, k: f"STT {s:.3f} vs KF {k:.3f} ({(s - k) / k:+.0%})"
                    if k else f"STT {s:.3f} vs KF {k:.3f}"))
        if {"kf", "state-head", "stt"} <= have:
            names = ("kf", "state-head", "stt")
            static = [_raw(results, n, cls, "motp_s", "velocity", "static") for n in names]
            fast = [_raw(results, n, cls, "motp_s", "velocity", "fast") for n in names]
            checks.append(_check(
                f"{cls}: state head has the best static MOTP_vel", static,
                lambda a, b, c: b <= min(a, c),
                lambda a, b, c: f"KF {a:.3f}, SH {b:.3f}, STT {c:.3f}"))
            checks.append(_check(
                f"{cls}: state head has the worst fast MOTP_vel", fast,
                lambda a, b, c: b >= max(a, c),
                lambda a, b, c: f"KF {a:.3f}, SH {b:.3f}, STT {c:.3f}"))
        joint, nojoint = training_key(10, True, "strong"), training_key(10, False, "strong")
        if {joint, nojoint} <= have:
            for m, title in (("mota", "MOTA"), ("s_mota", "S-MOTA")):
                checks.append(_check(
                    f"{cls}: joint optimisation helps {title}",
                    [_pct(results, joint, cls, m), _pct(results, nojoint, cls, m)],
                    lambda y, n: y > n, lambda y, n: f"Y {y:.1f} vs N {n:.1f} ({y - n:+.1f})"))
        lengths = [training_key(t, True, "strong") for t in ABLATION_LENGTHS]
        if set(lengths) <= have:
            s = [_pct(results, k, cls, "s_mota") for k in lengths]
            checks.append(_check(
                f"{cls}: S-MOTA grows with track length (3 < 5 < 10 < 20)", s,
                lambda *v: all(a < b for a, b in zip(v, v[1:], strict=False)),
                lambda *v: ", ".join(f"T={t}: {x:.1f}" for t, x in zip(ABLATION_LENGTHS, v,
                                                                       strict=True))))
            checks.append(_check(
                f"{cls}: S-MOTA at T=20 > T=3", [s[-1], s[0]], lambda a, b: a > b,
                lambda a, b: f"{a:.1f} vs {b:.1f} ({a - b:+.1f})"))
        weak = training_key(10, True, "weak")
        if {weak, "kf-weak"} <= have:
            checks.append(_check(
                f"{cls}: weak detector: S-MOTA STT > KF",
                [_pct(results, weak, cls, "s_mota"), _pct(results, "kf-weak", cls, "s_mota")],
                lambda s, k: s > k, lambda s, k: f"STT {s:.1f} vs KF {k:.1f} ({s - k:+.1f})"))
            checks.append(_check(
                f"{cls}: weak detector: MOTA STT >= KF",
                [_pct(results, weak, cls, "mota"), _pct(results, "kf-weak", cls, "mota")],
                lambda s, k: s >= k, lambda s, k: f"STT {s:.1f} vs KF {k:.1f} ({s - k:+.1f})"))
        if {"kf", "kf-weak"} <= have:
            checks.append(_check(
                f"{cls}: KF MOTA is lower on the weak detector",
                [_pct(results, "kf-weak", cls, "mota"), _pct(results, "kf", cls, "mota")],
                lambda w, s: w < s, lambda w, s: f"weak {w:.1f} vs strong {s:.1f}"))
    return checks


def checks_markdown(checks: Sequence[Check]) -> str:
    """The checks as a Markdown table."""
    mark = {True: "holds", False: "**does not hold**", None: "not run"}
    lines = ["| claim | result | numbers |", "|:---|:---|:---|"]
    lines += [f"| {c.name} | {mark[c.holds]} | {c.detail} |" for c in checks]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# The runner


@dataclasses.dataclass
class ExperimentResult:
    """What :func:`run_experiment` produced.

    Attributes:
        out: the run folder.
        plan: what was run.
        results: run label -> eval JSON dict.
        tables: table name -> Markdown text.
        checks: the trend checks.
        seconds: stage name -> wall seconds.
    """

    out: Path
    plan: Plan
    results: dict[str, dict[str, Any]]
    tables: dict[str, str]
    checks: list[Check]
    seconds: dict[str, float]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(data: Mapping[str, Any]) -> str:
    """Writes a flat mapping of scalars and lists (and one level of tables) as TOML."""
    flat = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, Mapping)]
    out = "\n".join(flat) + "\n"
    for k, v in data.items():
        if isinstance(v, Mapping):
            out += f"\n[{k}]\n" + "".join(f"{kk} = {_toml_value(vv)}\n" for kk, vv in v.items())
    return out


def _stt_checkpoint(config: ExperimentConfig, checkpoints: Path) -> Path | None:
    """Checkpoint of the Tables I/II STT run (None: the shipped one)."""
    if config.checkpoint == "ablation":
        return checkpoints / f"{training_key(10, True, 'strong')}.pt"
    if config.checkpoint:
        path = Path(config.checkpoint)
        if not path.is_file():
            raise InputError("checkpoint not found", path=path)
        return path.resolve()
    from sttrack.tracking.stt import packaged_checkpoint_path

    if not packaged_checkpoint_path().is_file():
        raise InputError("this installation ships no STT checkpoint; pass --checkpoint FILE, "
                         "or --checkpoint ablation to use the experiment's own T=10 checkpoint",
                         path=packaged_checkpoint_path())
    return None


def _checkpoint_info(path: Path | None) -> dict[str, Any]:
    """Provenance of a checkpoint: SHA-256 prefix, training steps, T, data-free summary."""
    import hashlib

    from sttrack.model.checkpoint import read_checkpoint
    from sttrack.tracking.stt import packaged_checkpoint_path

    path = packaged_checkpoint_path() if path is None else Path(path)
    payload = read_checkpoint(path)
    tc = payload.get("train_config", {})
    return {"sha256": hashlib.sha256(path.read_bytes()).hexdigest()[:16],
            "steps": tc.get("steps"), "batch_size": tc.get("batch_size"),
            "joint": tc.get("joint"), "track_length": payload["model_config"].get("track_length"),
            "d_model": payload["model_config"].get("d_model")}


def commands_script(p: Plan, config: ExperimentConfig, out: Path,
                    argv: Sequence[str] | None = None) -> str:
    """The equivalent ``sttrack`` commands, stage by stage, for a reader to re-run any piece."""
    q = shlex.quote
    lines = ["#!/bin/sh", "# Written by sttrack experiment: the same work, one stage at a time.",
             "set -e"]
    if argv:
        lines.append("# The run itself: " + " ".join(q(a) for a in argv))
    w = config.workers
    for s in p.splits:
        if s.source:
            args = ", ".join(json.dumps(v) for v in (str(out / "data" / s.source),
                                                     str(out / "data" / s.key), s.variant))
            call = f"from sttrack.perturbations import derive_split; derive_split({args})"
            lines.append(f"python -c {q(call)}")
            continue
        lines.append(f"sttrack simulate --out {q(str(out / 'data' / s.key))} --scenes {s.scenes} "
                     f"--frames {s.frames} --seed {s.seed} --detector {s.detector}")
    for t in p.trainings:
        ck = out / "checkpoints" / f"{t.key}.pt"
        lines.append(
            f"sttrack train --data {q(str(out / 'data' / t.split))} --out {q(str(ck))} "
            f"--config {q(str(out / 'train-ablation.toml'))} --track-length {t.track_length}"
            + ("" if t.joint else " --no-joint")
            + f" --cache-dir {q(str(out / 'cache' / t.split))}"
            f" --summary {q(str(ck.with_suffix('.json')))}")
    kf_cfg = f" --config {q(config.kf_config)}" if config.kf_config else ""
    for r in p.runs:
        data = q(str(out / "data" / r.split))
        tracks = q(str(out / "tracks" / r.label))
        ck_arg = ""
        if r.tracker == "stt":
            path = (out / "checkpoints" / f"{r.training}.pt" if r.training
                    else (Path(config.checkpoint) if config.checkpoint else None))
            ck_arg = f" --checkpoint {q(str(path))}" if path else ""
        cfg = kf_cfg if r.tracker != "stt" else ""
        lines.append(f"sttrack track --data {data} --tracker {r.tracker} --out {tracks}{ck_arg}{cfg} "
                     f"--workers {w} --stats {q(str(out / 'eval' / (r.label + '.stats.json')))}")
        lines.append(f"sttrack eval --data {data} --tracks {tracks} --level {config.level} "
                     f"--json {q(str(out / 'eval' / (r.label + '.json')))}")
    return "\n".join(lines) + "\n"


def _log(progress: bool, message: str) -> None:
    if progress:
        print(f"[experiment] {message}", file=sys.stderr, flush=True)


def run_experiment(tables: Sequence[str], out: str | Path, config: ExperimentConfig, *,
                   replace_previous_run: bool = False, progress: bool = True,
                   argv: Sequence[str] | None = None) -> ExperimentResult:
    """Simulates, trains, tracks and evaluates what the tables need, and writes the tables.

    Args:
        tables: ``table1``, ``table2``, ``table3`` and/or ``all``.
        out: the run folder (must be absent or empty, unless ``replace_previous_run`` and it
            holds an earlier run).
        config: the experiment settings.
        replace_previous_run: allow replacing an earlier run folder.
        progress: progress lines and bars on stderr.
        argv: the command line, recorded in ``commands.sh`` and ``report.md``.

    Returns:
        The results (the folder is complete when this returns).

    Raises:
        InputError: a bad setting, a missing checkpoint or an output folder in use.
    """
    from sttrack.commands._common import write_json_atomic
    from sttrack.data.simulate import simulate_dataset
    from sttrack.perturbations import derive_split
    from sttrack.pipeline import staged_output, track_and_evaluate
    from sttrack.report.tables import table_i, table_ii
    from sttrack.training.loop import train

    out = Path(out)
    p = plan(tables, config)
    if config.kf_config and not Path(config.kf_config).is_file():
        raise InputError("tracker config not found", path=config.kf_config)
    if config.train_config and p.trainings:
        train_config_for(p.trainings[0], config)  # fail on a bad TOML before any work
    seconds: dict[str, float] = {}
    started = time.perf_counter()
    with staged_output(out, replace_previous_run) as tmp:
        checkpoints = tmp / "checkpoints"
        needs_table1 = any(r.tracker == "stt" and r.training is None for r in p.runs)
        stt_default = _stt_checkpoint(config, checkpoints) if needs_table1 else None
        (tmp / "experiment.toml").write_text(to_toml(config.to_dict()))
        if p.trainings:
            # The full TrainConfig of the T=10 joint training; `sttrack train --config` with
            # --track-length / --no-joint gives every other ablation's (see commands.sh).
            reference = train_config_for(TrainingSpec("", 10, True, "strong"), config)
            (tmp / "train-ablation.toml").write_text(
                "# TrainConfig of the ablation trainings (sttrack train --config)\n"
                + to_toml(reference.to_dict()))

        for s in p.splits:
            t0 = time.perf_counter()
            if s.source:
                _log(progress, f"deriving {s.key}: {s.source} with {s.variant}")
                derive_split(tmp / "data" / s.source, tmp / "data" / s.key, s.variant)
                seconds[f"derive {s.key}"] = time.perf_counter() - t0
                continue
            _log(progress, f"simulating {s.key}: {s.scenes} segments x {s.frames} frames, seed "
                           f"{s.seed}, {s.detector} detector")
            simulate_dataset(tmp / "data" / s.key, scenes=s.scenes, frames=s.frames, seed=s.seed,
                             detector=s.detector, workers=config.workers, progress=progress)
            seconds[f"simulate {s.key}"] = time.perf_counter() - t0

        summaries: dict[str, dict[str, Any]] = {}
        for t in p.trainings:
            ck = checkpoints / f"{t.key}.pt"
            tc = train_config_for(t, config)
            _log(progress, f"training {t.key}: T={t.track_length}, joint={'Y' if t.joint else 'N'}"
                           f", {t.split}, {tc.steps} steps x batch {tc.batch_size}")
            t0 = time.perf_counter()
            summary = train(tmp / "data" / t.split, ck, tc, cache_dir=tmp / "cache" / t.split,
                            log_dir=checkpoints / f"{t.key}.tb", progress=progress)
            summary["wall_seconds"] = time.perf_counter() - t0
            summary["spec"] = dataclasses.asdict(t)
            write_json_atomic(ck.with_suffix(".json"), summary)
            summaries[t.key] = summary
            seconds[f"train {t.key}"] = summary["wall_seconds"]

        if not config.keep_cache:
            shutil.rmtree(tmp / "cache", ignore_errors=True)

        kf_cfg = Path(config.kf_config) if config.kf_config else None
        results: dict[str, dict[str, Any]] = {}
        runs_info: dict[str, dict[str, Any]] = {}
        for r in p.runs:
            checkpoint = (checkpoints / f"{r.training}.pt" if r.training else stt_default)
            configs = {r.tracker: kf_cfg} if kf_cfg is not None and r.tracker != "stt" else None
            _log(progress, f"tracking + evaluating {r.label} ({r.tracker} on {r.split})")
            (run,) = track_and_evaluate(
                tmp / "data" / r.split, tmp, [r.tracker], workers=config.workers,
                level=config.level, checkpoint=checkpoint if r.tracker == "stt" else None,
                configs=configs, label={r.tracker: r.label}, progress=progress)
            results[r.label] = run.result
            seconds[f"track+eval {r.label}"] = run.seconds
            runs_info[r.label] = {
                **dataclasses.asdict(r), "split": r.split, "seconds": run.seconds,
                "stats": run.stats,
                "checkpoint": (None if r.tracker != "stt" else
                               (f"checkpoints/{r.training}.pt" if r.training else
                                str(checkpoint) if checkpoint else "shipped")),
            }
            if r.tracker == "stt":
                runs_info[r.label]["checkpoint_info"] = _checkpoint_info(checkpoint)

        rendered: dict[str, str] = {}
        text: dict[str, str] = {}
        t1: dict[str, dict[str, Any]] = {k: results[k] for k in ("kf", "state-head", "stt")
                                         if k in results}
        if "table1" in p.tables:
            rendered["table1"], text["table1"] = table_i(t1), table_i(t1, fmt="text")
        if "table2" in p.tables:
            rendered["table2"], text["table2"] = table_ii(t1), table_ii(t1, fmt="text")
        if "table3" in p.tables:
            rendered["table3"] = table_iii(results, paper=True)
            text["table3"] = table_iii(results, fmt="text")
        conditions = robustness_conditions(config)
        if "robustness" in p.tables:
            rendered["robustness"] = robustness_table(results, conditions)
            text["robustness"] = robustness_table(results, conditions, fmt="text")
        for name in rendered:
            (tmp / f"{name}.md").write_text(rendered[name])
            (tmp / f"{name}.txt").write_text(text[name])
        checks = trend_checks(results)
        if "robustness" in p.tables:
            checks += robustness_checks(results, conditions)
        seconds["total"] = time.perf_counter() - started
        (tmp / "commands.sh").write_text(commands_script(p, config, out, argv))
        write_json_atomic(tmp / "results.json", {
            "tables": list(p.tables), "config": config.to_dict(),
            "argv": list(argv) if argv else None,
            "splits": [dataclasses.asdict(s) for s in p.splits],
            "trainings": summaries, "runs": runs_info, "seconds": seconds,
            "checks": [dataclasses.asdict(c) for c in checks], "results": results,
        })
        (tmp / "report.md").write_text(_report(p, config, rendered, checks, seconds, summaries,
                                               runs_info, argv))
    return ExperimentResult(out, p, results, rendered, checks, seconds)


def _report(p: Plan, config: ExperimentConfig, tables: Mapping[str, str], checks: Sequence[Check],
            seconds: Mapping[str, float], summaries: Mapping[str, Mapping[str, Any]],
            runs: Mapping[str, Mapping[str, Any]], argv: Sequence[str] | None) -> str:
    titles = {"table1": "Table I: association (LEVEL_2, %)",
              "table2": "Table II: state accuracy MOTP_S (m/s, m/s²; |MOTP| = large-error count)",
              "table3": "Table III: ablations (LEVEL_2, %; the paper's WOD numbers in "
                        "parentheses)",
              "robustness": ROBUSTNESS_TITLE}
    parts = ["# sttrack experiment: " + ", ".join(p.tables), ""]
    if argv:
        parts += ["Command: `" + " ".join(shlex.quote(a) for a in argv) + "`", ""]
    parts += [
        f"Validation: {config.val_scenes} segments x {config.val_frames} frames, seed "
        f"{config.val_seed}. "
        + (f"Ablation training: {config.train_scenes} segments x {config.train_frames} frames, "
           f"seed {config.train_seed}, {config.train_steps} steps x batch {config.train_batch} "
           "per checkpoint." if p.trainings else ""), ""]
    for name, body in tables.items():
        parts += [f"## {titles[name]}", "", body]
    if checks:
        parts += ["## Targets and trends", "", checks_markdown(checks)]
    if summaries:
        parts += ["## Ablation trainings", "",
                  "| checkpoint | T | joint | data | steps | samples/s | val assoc acc | "
                  "val vel err (m/s) | wall (s) |", "|:---|---:|:---|:---|---:|---:|---:|---:|---:|"]
        for key, s in summaries.items():
            spec, val = s["spec"], s.get("val", {})
            parts.append(
                f"| {key} | {spec['track_length']} | {'Y' if spec['joint'] else 'N'} | "
                f"train-{spec['detector']} | {s['steps']} | {s['samples_per_s']:.0f} | "
                f"{val.get('assoc_accuracy', float('nan')):.3f} | "
                f"{val.get('vel_err_mps', float('nan')):.3f} | {s['wall_seconds']:.0f} |")
        parts.append("")
    parts += ["## Tracking runs", "", "| run | tracker | split | checkpoint (steps, sha256) | "
              "frames | step p50 (ms) | step p99 (ms) | track + eval (s) |",
              "|:---|:---|:---|:---|---:|---:|---:|---:|"]
    for label, r in runs.items():
        st, ck = r["stats"], r.get("checkpoint_info")
        where = r["checkpoint"] or "-"
        if ck:
            where += f" ({ck['steps']}, {ck['sha256'][:8]})"
        parts.append(f"| {label} | {r['tracker']} | {r['split']} | {where} | "
                     f"{st['frames']} | {st['step_ms_p50']:.2f} | {st['step_ms_p99']:.2f} | "
                     f"{r['seconds']:.1f} |")
    parts += ["", "## Run times (s)", "", "| stage | seconds |", "|:---|---:|"]
    parts += [f"| {k} | {v:.1f} |" for k, v in seconds.items()]
    parts += ["", "Equivalent stage-by-stage commands: `commands.sh`.", ""]
    return "\n".join(parts)
