"""Tests of ``sttrack experiment``: the plan, Table III, the trend checks and a tiny real run."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import DatasetFolder, read_tracks_folder
from sttrack.errors import InputError
from sttrack.experiments import (
    PAPER_TABLE_III,
    TABLE_III_ROWS,
    ExperimentConfig,
    TrainingSpec,
    expand_tables,
    plan,
    table_iii,
    to_toml,
    train_config_for,
    trend_checks,
)
from sttrack.model.checkpoint import read_checkpoint
from sttrack.training.loop import TrainConfig

TINY_TRAIN_TOML = """\
lr = 0.003
val_samples = 128
[model]
d_model = 16
heads = 2
ff_dim = 32
tf_layers = 1
tdi_layers = 1
"""

ABLATIONS = {  # checkpoint key -> (T, joint, detector)
    "stt-t3": (3, True, "strong"), "stt-t5": (5, True, "strong"),
    "stt-t10": (10, True, "strong"), "stt-t20": (20, True, "strong"),
    "stt-t10-nojoint": (10, False, "strong"), "stt-t10-weak": (10, True, "weak"),
}


# ---------------------------------------------------------------------------------------------
# Plan and config (no computation)


@pytest.mark.parametrize(("tables", "checkpoint", "splits", "trainings", "runs"), [
    (["table1"], "", ["val-strong"], [], ["kf", "state-head", "stt"]),
    (["table2", "table1"], "", ["val-strong"], [], ["kf", "state-head", "stt"]),
    (["table1"], "ablation", ["val-strong", "train-strong"], ["stt-t10"],
     ["kf", "state-head", "stt"]),
    (["table3"], "", ["val-strong", "val-weak", "train-strong", "train-weak"],
     ["stt-t3", "stt-t5", "stt-t10", "stt-t10-nojoint", "stt-t20", "stt-t10-weak"],
     ["stt-t10-nojoint", "stt-t10", "stt-t3", "stt-t5", "stt-t20", "kf-weak", "stt-t10-weak",
      "kf"]),
    (["all"], "", ["val-strong", "val-weak", "train-strong", "train-weak"],
     ["stt-t3", "stt-t5", "stt-t10", "stt-t10-nojoint", "stt-t20", "stt-t10-weak"],
     ["kf", "state-head", "stt", "stt-t10-nojoint", "stt-t10", "stt-t3", "stt-t5", "stt-t20",
      "kf-weak", "stt-t10-weak"]),
], ids=["table1", "table1+2 share runs", "table1 with ablation checkpoint", "table3", "all"])
def test_plan_runs_each_thing_once(tables, checkpoint, splits, trainings, runs):
    p = plan(tables, ExperimentConfig(checkpoint=checkpoint))
    assert [s.key for s in p.splits] == splits
    assert [t.key for t in p.trainings] == trainings
    assert [r.label for r in p.runs] == runs
    for t in p.trainings:
        assert (t.track_length, t.joint, t.detector) == ABLATIONS[t.key]
    for r in p.runs:
        assert r.split == ("val-weak" if r.label.endswith("weak") else "val-strong")
        # Table III's STT rows run their own checkpoint; Table I's stt the chosen one.
        if r.tracker == "stt" and r.label != "stt":
            assert r.training == r.label


def test_plan_seeds_keep_training_and_evaluation_apart():
    p = plan(["all"], ExperimentConfig(val_seed=3, train_seed=1234, val_scenes=5,
                                       train_scenes=7))
    val = [s for s in p.splits if s.key.startswith("val")]
    train = [s for s in p.splits if s.key.startswith("train")]
    assert {s.seed for s in val} == {3} and {s.scenes for s in val} == {5}
    assert {s.seed for s in train} == {1234} and {s.scenes for s in train} == {7}
    assert {s.detector for s in val} == {"strong", "weak"}


@pytest.mark.parametrize("changes", [
    {"val_seed": 0}, {"val_seed": 1000}, {"train_seed": 999}, {"train_steps": 0},
    {"warmup_fraction": 1.0}, {"level": 3}, {"val_frames": 1},
], ids=["val seed 0", "val seed in training range", "training seed in eval range",
        "no steps", "all warm-up", "level 3", "one frame"])
def test_config_rejects_bad_settings(changes):
    with pytest.raises(ValueError):
        ExperimentConfig(**changes)


def test_config_from_toml_names_unknown_keys(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text("val_scenes = 3\ntrain_stpes = 5\n")
    with pytest.raises(InputError, match="train_stpes"):
        ExperimentConfig.from_toml(path)
    path.write_text("val_scenes = 3\ntrain_steps = 5\n")
    cfg = ExperimentConfig.from_toml(path)
    assert (cfg.val_scenes, cfg.train_steps, cfg.val_frames) == (3, 5, 200)


@pytest.mark.parametrize("names", [["table4"], [], ["all", "bogus"]],
                         ids=["unknown", "none", "unknown beside all"])
def test_expand_tables_rejects(names):
    with pytest.raises(InputError):
        expand_tables(names)


def test_ablation_train_config(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text(TINY_TRAIN_TOML)
    cfg = ExperimentConfig(train_steps=40, train_batch=64, warmup_fraction=0.25,
                           train_seed=2000, train_config=str(base), workers=1)
    tc = train_config_for(TrainingSpec("x", 5, False, "weak"), cfg)
    assert (tc.steps, tc.batch_size, tc.warmup_steps, tc.seed) == (40, 64, 10, 2000)
    assert (tc.samples.track_length, tc.joint, tc.model.d_model, tc.lr) == (5, False, 16, 0.003)
    # The TOML written for `sttrack train --config` reads back as the same config.
    path = tmp_path / "written.toml"
    path.write_text(to_toml(tc.to_dict()))
    assert TrainConfig.from_toml(path) == tc


# ---------------------------------------------------------------------------------------------
# Table III and the checks on hand-made results


def _result(mota: float, s_mota: float, vel: float = 0.2, acc: float = 0.4,
            vel_static: float = 0.1, vel_fast: float = 0.3,
            pedestrian: tuple[float, float] | None = None) -> dict:
    """An eval JSON dict; ``pedestrian`` (MOTA, S-MOTA) defaults to the vehicle's."""
    motp = {"velocity": {"static": vel_static, "slow": vel, "fast": vel_fast, "all": vel,
                         "num_large_errors": 1},
            "acceleration": {"static": acc, "slow": acc, "fast": acc, "all": acc,
                             "num_large_errors": 2}}
    cls = {"num_objects_gt": 100, "mota": mota, "s_mota": s_mota, "fp": 0.1, "miss": 0.3,
           "mismatch": 0.001, "motp": 0.2, "score_cutoff": 0.5, "s_mota_score_cutoff": 0.5,
           "idf1": 0.5, "hota": 0.5, "motp_s": motp}
    ped = dict(cls)
    if pedestrian is not None:
        ped["mota"], ped["s_mota"] = pedestrian
    return {"level": 2, "classes": {"vehicle": cls, "pedestrian": ped}}


def _paper_like_results() -> dict:
    """Results that follow every trend of the paper (values: the paper's Table III)."""
    results = {}
    for row in TABLE_III_ROWS:
        ref = PAPER_TABLE_III[(row.block, row.tracker, row.detector, row.track_length,
                               row.joint)]
        results[row.run] = _result(ref[0] / 100, ref[1] / 100,
                                   pedestrian=(ref[2] / 100, ref[3] / 100))
    results["stt"] = _result(0.582, 0.480, vel=0.095, acc=0.116, vel_static=0.049,
                             vel_fast=0.235, pedestrian=(0.599, 0.552))
    results["kf"] = _result(0.565, 0.346, vel=0.176, acc=0.418, vel_static=0.117,
                            vel_fast=0.260, pedestrian=(0.597, 0.418))
    results["state-head"] = _result(0.565, 0.30, vel=0.098, acc=0.179, vel_static=0.016,
                                    vel_fast=0.372)
    return results


def test_table_iii_layout_and_best_marks():
    results = _paper_like_results()
    del results["stt-t5"]
    md = table_iii(results)
    lines = md.strip().splitlines()
    assert len(lines) == 2 + 3 + len(TABLE_III_ROWS)  # header, rule, 3 block titles, rows
    rows = [line for line in lines[2:] if not line.startswith("| **")]
    assert len(rows) == len(TABLE_III_ROWS)
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in rows]
    assert cells[0][:4] == ["STT", "strong (SWFormer-like)", "10", "N"]
    assert cells[0][4:] == ["56.4", "30.9", "55.9", "13.1"]
    assert cells[1][4:] == ["**58.2**", "**48.0**", "**59.9**", "**55.2**"]
    assert cells[3][4:] == ["-"] * 4  # T=5 missing
    assert cells[5][5] == "**49.2**"  # best S-MOTA of the track-length block: T=20
    assert cells[6][:4] == ["KF", "weak (pillar-like)", "N/A", "N/A"]
    text = table_iii(results, fmt="text")
    assert "-- track length" in text and "49.2*" in text
    with_paper = table_iii(results, paper=True)
    assert "56.4 (56.4)" in with_paper


def test_trend_checks_hold_on_paper_numbers_and_fail_when_reversed():
    results = _paper_like_results()
    checks = {c.name: c for c in trend_checks(results)}
    assert len(checks) == 2 * 13
    # The paper's own numbers (its vehicle MOTP_S for both classes): every target and trend holds.
    assert all(c.holds for c in checks.values()), [n for n, c in checks.items() if not c.holds]
    assert checks["vehicle: S-MOTA STT >= KF + 10"].detail == "STT 48.0 vs KF 34.6 (+13.4)"

    results["stt-t10-nojoint"] = _result(0.60, 0.50)
    results["stt-t20"] = _result(0.58, 0.40)
    results["stt"] = _result(0.50, 0.40, vel=0.17)
    checks = {c.name: c for c in trend_checks(results)}
    for name in ("vehicle: joint optimisation helps MOTA",
                 "vehicle: joint optimisation helps S-MOTA",
                 "vehicle: S-MOTA grows with track length (3 < 5 < 10 < 20)",
                 "vehicle: MOTA STT >= KF", "vehicle: S-MOTA STT >= KF + 10",
                 "vehicle: MOTP_vel (all) of STT >= 30% below KF"):
        assert checks[name].holds is False, name
    assert checks["vehicle: S-MOTA at T=20 > T=3"].holds is True  # 40.0 > 37.7
    assert checks["pedestrian: joint optimisation helps S-MOTA"].holds is True  # 55.2 > 50.0


def test_trend_checks_skip_absent_runs():
    results = {"kf": _result(0.5, 0.3), "kf-weak": _result(0.45, 0.25)}
    names = [c.name for c in trend_checks(results)]
    assert names == ["vehicle: KF MOTA is lower on the weak detector",
                     "pedestrian: KF MOTA is lower on the weak detector"]


# ---------------------------------------------------------------------------------------------
# CLI errors


@pytest.mark.parametrize(("argv", "message"), [
    (["experiment", "table9", "--out", "{tmp}/o"], "unknown experiment 'table9'"),
    (["experiment", "table1", "--out", "{tmp}/o", "--checkpoint", "{tmp}/none.pt"],
     "checkpoint not found"),
    (["experiment", "table1", "--out", "{tmp}/o", "--config", "{tmp}/bad.toml"],
     "unknown key(s) scenes"),
    (["experiment", "table1", "--out", "{tmp}/full"], "not empty"),
], ids=["unknown table", "missing checkpoint", "bad config key", "output in use"])
def test_cli_bad_input_is_one_line(tmp_path, capsys, argv, message):
    (tmp_path / "bad.toml").write_text("scenes = 3\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep me")
    with pytest.raises(SystemExit) as exc:
        main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert (tmp_path / "full" / "x").read_text() == "keep me"
    assert not (tmp_path / "o").exists()


def test_cli_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["experiment", "table3", "--out", str(out), "--train-steps", "7", "--dry-run"]) \
        is None
    script = capsys.readouterr().out
    assert script.count("sttrack train ") == 6 and script.count("sttrack track ") == 8
    assert script.count("sttrack simulate ") == 4 and "--no-joint" in script
    assert f"--config {out}/train-ablation.toml --track-length 20 " in script
    assert not out.exists()


def test_cli_flags_override_the_config_file(tmp_path, capsys):
    (tmp_path / "exp.toml").write_text("val_scenes = 9\ntrain_scenes = 4\nval_seed = 5\n")
    assert main(["experiment", "all", "--out", str(tmp_path / "o"), "--config",
                 str(tmp_path / "exp.toml"), "--val-scenes", "3", "--dry-run"]) is None
    script = capsys.readouterr().out
    assert "val-strong --scenes 3 --frames 200 --seed 5 --detector strong" in script
    assert "train-weak --scenes 4 --frames 200 --seed 1000 --detector weak" in script


def _stat(pid: int) -> list[str] | None:
    """The fields of ``/proc/PID/stat`` after the command name (state first), None if gone."""
    from pathlib import Path

    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _children(pid: int) -> dict[int, str]:
    """The live (not yet exited) child processes of ``pid``: process id -> start time."""
    from pathlib import Path

    out = {}
    for path in Path("/proc").glob("[0-9]*/stat"):
        fields = _stat(int(path.parent.name))
        if fields is not None and int(fields[1]) == pid and fields[0] != "Z":
            out[int(path.parent.name)] = fields[19]
    return out


def _exits(pid: int, started: str, within_s: float = 10.0) -> bool:
    """Whether the process ``pid`` that started at ``started`` exits within ``within_s``.

    Exited means gone, a zombie (its files, the pipes among them, are closed), or the id taken by
    a newer process. SIGKILL takes effect when the killed process is next scheduled, so a process
    may still be on its way out when its pipes reach EOF: the state is polled, not read once.
    """
    import time

    deadline = time.monotonic() + within_s
    while True:
        fields = _stat(pid)
        if fields is None or fields[0] == "Z" or fields[19] != started:
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("workers", [1, 2], ids=["1 worker", "2 workers"])
def test_sigterm_removes_the_staging_folder(tmp_path, workers):
    """The signal is sent once the run is in a known state, not after a guessed sleep: with one
    worker once the staging folder exists, with two once both pool workers have been forked (the
    path whose workers could outlive the run and keep stderr open)."""
    import os
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "sttrack.cli", "experiment", "table1", "--out",
                             str(tmp_path / "o"), "--val-scenes", "50", "--workers", str(workers)],
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300  # a bound on a cold start of a loaded machine, no timing
        pool: dict[int, str] = {}
        while time.monotonic() < deadline and proc.poll() is None:
            pool = _children(proc.pid)
            if list(tmp_path.glob(".o.*")) and len(pool) == (workers if workers > 1 else 0):
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"the run never reached its {workers}-worker stage")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)  # EOF on stderr: no worker holds it any more
        assert proc.returncode == 130 and err.strip().splitlines()[-1] == "sttrack: aborted"
        assert not list(tmp_path.glob(".o.*")) and not (tmp_path / "o").exists()
        assert all(_exits(pid, started) for pid, started in pool.items()), \
            "a pool worker outlived the run"
    finally:
        proc.kill()
        for pid, started in pool.items():  # a failed run leaves no orphan behind
            if not _exits(pid, started, within_s=0.0):
                os.kill(pid, signal.SIGKILL)


_UNREGISTERED_WORKER = """
import os, signal, sys, time
from sttrack.commands.experiment import _abort
signal.signal(signal.SIGTERM, _abort)
pid = os.fork()  # a worker multiprocessing does not know of (yet): it holds stderr open
if pid == 0:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # and would not even stop on SIGTERM
    time.sleep(120)
    os._exit(0)
print(pid, flush=True)
time.sleep(120)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_kills_workers_multiprocessing_has_not_registered():
    """The [2 workers] case above hung now and then: a pool worker forked just before the signal
    was not in ``multiprocessing.active_children()``, outlived the run and kept stderr open."""
    import contextlib
    import os
    import signal

    proc = subprocess.Popen([sys.executable, "-c", _UNREGISTERED_WORKER],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    child = int(proc.stdout.readline())
    started = _children(proc.pid)[child]
    try:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)  # EOF on stderr: no process holds it any more
        assert proc.returncode == 130 and err.strip().splitlines()[-1] == "sttrack: aborted"
        assert _exits(child, started), "the unregistered worker outlived the run"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child, signal.SIGKILL)
        proc.kill()


def test_cli_rejects_evaluation_seed_outside_range(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sttrack.cli", "experiment", "table1", "--out",
                           str(tmp_path / "o"), "--seed", "1500"], capture_output=True, text=True)
    assert proc.returncode == 2 and "1500" in proc.stderr


# ---------------------------------------------------------------------------------------------
# A tiny real run of every table


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("experiment")
    (root / "train.toml").write_text(TINY_TRAIN_TOML)
    out = root / "out"
    argv = ["experiment", "all", "--out", str(out), "--val-scenes", "2", "--val-frames", "30",
            "--train-scenes", "2", "--train-frames", "30", "--train-steps", "20",
            "--train-batch", "32", "--train-config", str(root / "train.toml"),
            "--checkpoint", "ablation", "--workers", "1", "--seed", "11"]
    assert main(argv) is None
    return out


def test_tiny_run_writes_every_table(tiny_run):
    out = tiny_run
    for name in ("table1", "table2", "table3"):
        assert (out / f"{name}.md").read_text().startswith("| Tracker |")
        assert (out / f"{name}.txt").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "## Table III" in report and "## Targets and trends" in report
    table1 = (out / "table1.md").read_text().splitlines()
    assert [line.split("|")[1].strip() for line in table1[2:]] == ["kf", "state-head", "stt"]
    table3 = (out / "table3.md").read_text().splitlines()
    assert len(table3) == 2 + 3 + len(TABLE_III_ROWS)
    info = json.loads((out / "results.json").read_text())
    assert info["config"]["val_seed"] == 11 and info["config"]["train_steps"] == 20
    # Every number in the tables comes from the written eval JSON of its run.
    for label, result in info["results"].items():
        assert json.loads((out / "eval" / f"{label}.json").read_text()) == result
    t3 = info["results"]["stt-t3"]["classes"]["vehicle"]
    row = table3[6].split("|")  # header, rule, block 1 title + 2 rows, block 2 title, T=3
    assert row[3].strip() == "3" and f"{100 * t3['mota']:.1f} (58.1)" in row[5]
    assert not list(out.parent.glob(".out.*"))  # no staging folder left behind
    assert not (out / "cache").exists()  # sample caches deleted without --keep-cache


def test_tiny_run_each_ablation_ran_with_its_own_setting(tiny_run):
    out = tiny_run
    info = json.loads((out / "results.json").read_text())
    assert set(info["trainings"]) == set(ABLATIONS)
    weights = {}
    for key, (t, joint, detector) in ABLATIONS.items():
        payload = read_checkpoint(out / "checkpoints" / f"{key}.pt")
        assert payload["model_config"]["track_length"] == t, key
        assert payload["train_config"]["samples"]["track_length"] == t, key
        assert payload["train_config"]["joint"] is joint, key
        assert payload["train_config"]["steps"] == 20 and payload["training"]["step"] == 20
        assert payload["model_config"]["d_model"] == 16  # from --train-config
        assert info["trainings"][key]["spec"]["detector"] == detector
        run = info["runs"][key]
        assert run["checkpoint"] == f"checkpoints/{key}.pt"
        assert run["checkpoint_info"]["track_length"] == t and run["checkpoint_info"]["steps"] == 20
        assert run["split"] == f"val-{detector}"
        weights[key] = payload["model"]
    # The no-joint run trained the association first, then the heads alone: its weights differ
    # from the joint run of the same T and seed.
    some = next(k for k in weights["stt-t10"] if weights["stt-t10"][k].dtype.is_floating_point)
    assert not np.allclose(weights["stt-t10"][some].numpy(),
                           weights["stt-t10-nojoint"][some].numpy())
    # The shared T=10 joint checkpoint also filled Table I (checkpoint ablation).
    assert info["runs"]["stt"]["checkpoint"].endswith("checkpoints/stt-t10.pt")
    commands = (out / "commands.sh").read_text()
    assert "--track-length 3 " in commands and "--no-joint" in commands
    assert commands.count("sttrack train ") == len(ABLATIONS)


def test_tiny_run_weak_and_strong_see_the_same_world(tiny_run):
    strong = DatasetFolder(tiny_run / "data" / "val-strong")
    weak = DatasetFolder(tiny_run / "data" / "val-weak")
    names = strong.segment_names()
    assert names == weak.segment_names() and len(names) == 2
    a, b = strong.read_segment(names[0]), weak.read_segment(names[0])
    np.testing.assert_array_equal(a.labels.boxes, b.labels.boxes)
    assert len(a.detections) != len(b.detections) or not np.allclose(a.detections.boxes,
                                                                     b.detections.boxes)
    train = DatasetFolder(tiny_run / "data" / "train-strong").segment_names()
    assert all("s1000" in n for n in train) and all("s11-" in n for n in names)
    # Different checkpoints really gave different tracks.
    t3 = read_tracks_folder(tiny_run / "tracks" / "stt-t3")[names[0]]
    t20 = read_tracks_folder(tiny_run / "tracks" / "stt-t20")[names[0]]
    assert len(t3) != len(t20) or not np.allclose(t3.boxes, t20.boxes)


def test_tiny_run_refuses_to_overwrite_without_replace(tiny_run, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "table1", "--out", str(tiny_run), "--checkpoint", "ablation"])
    assert exc.value.code == 2
    assert "not empty" in capsys.readouterr().err
    assert (tiny_run / "table3.md").exists()


@pytest.mark.slow
def test_same_settings_give_the_same_tables_and_results(tiny_run, tmp_path):
    """A second identical run (other output folder) reproduces every table and eval JSON."""
    info = json.loads((tiny_run / "results.json").read_text())
    argv = info["argv"] or []
    assert not argv  # run through main(), not the console script
    (tmp_path / "train.toml").write_text(TINY_TRAIN_TOML)
    again = tmp_path / "again"
    assert main(["experiment", "all", "--out", str(again), "--val-scenes", "2", "--val-frames",
                 "30", "--train-scenes", "2", "--train-frames", "30", "--train-steps", "20",
                 "--train-batch", "32", "--train-config", str(tmp_path / "train.toml"),
                 "--checkpoint", "ablation", "--workers", "1", "--seed", "11"]) is None
    for name in ("table1.md", "table2.md", "table3.md"):
        assert (again / name).read_text() == (tiny_run / name).read_text(), name
    for path in sorted((tiny_run / "eval").glob("*.json")):
        if not path.name.endswith(".stats.json"):
            assert (again / "eval" / path.name).read_bytes() == path.read_bytes(), path.name


# ---------------------------------------------------------------------------------------------
# The robustness experiment


ROBUSTNESS_RUNS = ["kf", "stt", "kf-yaw+35", "stt-yaw+35", "kf-yaw-120", "stt-yaw-120",
                   "kf-noapp", "stt-noapp", "kf-nomotion", "stt-nomotion", "kf-drop10",
                   "stt-drop10", "kf-weak", "stt-weak"]


def test_plan_of_the_robustness_experiment():
    p = plan(["robustness"], ExperimentConfig())
    assert [r.label for r in p.runs] == ROBUSTNESS_RUNS
    assert [(s.key, s.source, s.variant) for s in p.splits] == [
        ("val-strong", "", ""), ("val-weak", "", ""),
        ("val-strong-yaw+35", "val-strong", "yaw+35"),
        ("val-strong-yaw-120", "val-strong", "yaw-120"),
        ("val-strong-noapp", "val-strong", "noapp"),
        ("val-strong-nomotion", "val-strong", "nomotion"),
        ("val-strong-drop10", "val-strong", "drop10")]
    assert p.trainings == ()
    assert {r.split for r in p.runs} == {s.key for s in p.splits}
    assert all(r.training is None for r in p.runs)
    # "all" is the paper's tables; robustness with them shares their kf, stt and kf-weak runs
    assert "robustness" not in plan(["all"], ExperimentConfig()).tables
    both = plan(["all", "robustness"], ExperimentConfig(checkpoint="ablation"))
    labels = [r.label for r in both.runs]
    assert len(labels) == len(set(labels)) and set(ROBUSTNESS_RUNS) <= set(labels)
    assert {r.training for r in both.runs if r.tracker == "stt" and r.label in ROBUSTNESS_RUNS} \
        == {"stt-t10"}
    other = plan(["robustness"], ExperimentConfig(robustness_yaw_deg=(90.0,),
                                                  robustness_drop_percent=25.0))
    assert [r.label for r in other.runs][2:4] == ["kf-yaw+90", "stt-yaw+90"]
    assert "val-strong-drop25" in [s.key for s in other.splits]


@pytest.mark.parametrize("changes", [{"robustness_yaw_deg": (0.0,)},
                                     {"robustness_drop_percent": 100.0},
                                     {"robustness_drop_percent": 0.0}],
                         ids=["no rotation", "every frame dropped", "no frame dropped"])
def test_robustness_settings_are_checked(changes):
    with pytest.raises(ValueError, match="robustness"):
        ExperimentConfig(**changes)


@pytest.fixture(scope="module")
def robustness_run(tmp_path_factory):
    from sttrack.tracking.stt import packaged_checkpoint_path

    if not packaged_checkpoint_path().is_file():
        pytest.skip("no shipped checkpoint")
    out = tmp_path_factory.mktemp("robustness") / "out"
    assert main(["experiment", "robustness", "--out", str(out), "--val-scenes", "1",
                 "--val-frames", "40", "--workers", "1", "--seed", "12"]) is None
    return out


def test_robustness_run_end_to_end(robustness_run):
    out = robustness_run
    info = json.loads((out / "results.json").read_text())
    assert list(info["results"]) == ROBUSTNESS_RUNS
    for label, result in info["results"].items():
        assert json.loads((out / "eval" / f"{label}.json").read_text()) == result
    table = (out / "robustness.md").read_text().splitlines()
    assert table[0].startswith("| Condition | Tracker | Vehicle MOTA↑ | Vehicle S-MOTA↑ |")
    assert len(table) == 2 + len(ROBUSTNESS_RUNS)
    titles = [line.split("|")[1].strip() for line in table[2::2]]
    assert titles == ["plain (strong detector)", "ego yaw +35°", "ego yaw -120°",
                      "no appearance features", "no detector motion", "10 % of frames dropped",
                      "weak detector"]
    # a cell is the run's number: the STT row of the -120 degree block, pedestrian MOTP_acc
    row = table[7].split("|")
    assert row[2].strip() in ("STT", "**STT**")
    acc = info["results"]["stt-yaw-120"]["classes"]["pedestrian"]["motp_s"]["acceleration"]["all"]
    assert row[10].strip().strip("*") == f"{acc:.3f}"
    # the KF is exactly invariant to the ego's yaw, and STT's frame makes it so too
    for tracker in ("kf", "stt"):
        for angle in ("+35", "-120"):
            rotated = info["results"][f"{tracker}-yaw{angle}"]["classes"]
            for cls, plain in info["results"][tracker]["classes"].items():
                for key in ("mota", "s_mota", "fp", "miss", "mismatch"):
                    assert rotated[cls][key] == plain[key], (tracker, angle, cls, key)
    checks = {c["name"]: c["holds"] for c in info["checks"]}
    assert checks["vehicle, ego yaw +35°: KF MOTA and S-MOTA unchanged"] is True
    assert checks["pedestrian, ego yaw -120°: STT MOTA and S-MOTA within 1.5 points of the "
                  "plain split"] is True
    report = (out / "report.md").read_text()
    assert "## Robustness: STT vs KF" in report and "ego yaw -120°: STT S-MOTA >= KF + 5" in report


def test_robustness_run_derived_splits_change_one_thing(robustness_run):
    data = robustness_run / "data"
    plain = DatasetFolder(data / "val-strong")
    name = plain.segment_names()[0]
    seg = plain.read_segment(name)
    noapp = DatasetFolder(data / "val-strong-noapp").read_segment(name)
    assert np.isnan(noapp.detections.features).all() and not np.isnan(seg.detections.features).all()
    np.testing.assert_array_equal(noapp.detections.boxes, seg.detections.boxes)
    nomotion = DatasetFolder(data / "val-strong-nomotion").read_segment(name)
    assert np.isnan(nomotion.detections.speed).all()
    np.testing.assert_array_equal(nomotion.labels.speed, seg.labels.speed)
    drop = DatasetFolder(data / "val-strong-drop10").read_segment(name)
    assert len(drop.timestamps_micros) == 36 and drop.timestamps_micros[0] == seg.timestamps_micros[0]
    yaw = DatasetFolder(data / "val-strong-yaw+35").read_segment(name)
    assert not np.allclose(yaw.detections.boxes[:, :2], seg.detections.boxes[:, :2])
    assert DatasetFolder(data / "val-weak").segment_names() == [name]  # the same world, weak
    commands = (robustness_run / "commands.sh").read_text()
    assert commands.count("derive_split(") == 5
