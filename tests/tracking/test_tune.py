"""Tuning: the search improves a bad start, writes a loadable config, and errors cleanly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.data.schema import TableKind
from sttrack.tracking.base import build_tracker
from sttrack.tracking.kalman import KalmanConfig
from sttrack.tracking.lifecycle import LifecycleConfig
from sttrack.tracking.tuning import score_config, tune

from .synth import segment_from_world, trajectory


def labelled_segment(name: str, frames: int = 20, seed: int = 0) -> Segment:
    rng = np.random.default_rng(seed)
    trajs = [trajectory(frames, *rng.uniform(10, 40, 2), *rng.uniform(-8, 8, 2)) for _ in range(3)]
    world = np.stack(trajs, 1)
    seg = segment_from_world(world, np.array([1, 1, 1], np.int8), noise_m=0.05, seed=seed,
                             name=name)
    # labels: the exact boxes in the vehicle frame (the detections without noise)
    clean = segment_from_world(world, np.array([1, 1, 1], np.int8), name=name)
    n = len(clean.detections)
    labels = BoxTable.from_columns(
        TableKind.LABELS, clean.detections.timestamps_micros, clean.detections.boxes,
        clean.detections.types, speed=np.zeros((n, 2)), accel=np.zeros((n, 2)),
        object_ids=np.tile(["a", "b", "c"], frames), num_lidar_points=np.full(n, 100))
    return Segment(name, seg.timestamps_micros, seg.world_from_vehicle, seg.detections, labels)


def test_tune_improves_a_bad_start():
    segs = [labelled_segment("s0"), labelled_segment("s1", seed=1)]
    bad = KalmanConfig(lifecycle=LifecycleConfig(min_hits=3, birth_score=0.95))
    start_obj, _ = score_config(bad, segs)
    best, trials = tune(bad, segs, rounds=1, keys=["lifecycle.birth_score", "lifecycle.min_hits"])
    assert trials[0].key == "start" and trials[0].objective == pytest.approx(start_obj)
    assert max(t.objective for t in trials) > start_obj + 0.1
    assert best.lifecycle.birth_score < 0.95
    kept = [t for t in trials if t.kept]
    assert kept[-1].objective == pytest.approx(score_config(best, segs)[0])
    # deterministic
    best2, trials2 = tune(bad, segs, rounds=1, keys=["lifecycle.birth_score", "lifecycle.min_hits"])
    assert best2 == best and [t.objective for t in trials2] == [t.objective for t in trials]


def test_tune_command_writes_loadable_config(tmp_path):
    folder = DatasetFolder(tmp_path / "train")
    folder.write_segment(labelled_segment("s0"))
    out = tmp_path / "kf.toml"
    log = tmp_path / "log.json"
    main(["tune", "--data", str(folder.root), "--out", str(out), "--keys", "lifecycle.min_hits",
          "--rounds", "1", "--log", str(log)])
    text = out.read_text()
    assert "[kf]" in text and '["state-head"]' in text and "Objective" in text
    for name in ("kf", "state-head"):
        tracker = build_tracker(name, out)
        assert tracker.config.lifecycle.min_hits in (1, 2, 3)
    trials = json.loads(log.read_text())
    assert trials[0]["key"] == "start" and len(trials) == 3


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--keys", "nope.q"], "unknown tuning key"), (["--data", "{tmp}/missing"], "not found")],
    ids=["unknown key", "missing data"],
)
def test_tune_errors(tmp_path, capsys, args, message):
    folder = DatasetFolder(tmp_path / "train")
    folder.write_segment(labelled_segment("s0", frames=5))
    args = [a.format(tmp=tmp_path) for a in args]
    if "--data" not in args:
        args += ["--data", str(folder.root)]
    with pytest.raises(SystemExit) as exc:
        main(["tune", *args, "--out", str(tmp_path / "o.toml")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
