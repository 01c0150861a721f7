"""Tuning: the search improves a bad start, writes a loadable config, and errors cleanly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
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


def cluttered_segment(name: str, frames: int = 20, seed: int = 0) -> Segment:
    """labelled_segment plus unlabelled ghosts, each detected on two consecutive frames: the
    best min_hits is not the shipped one (ghosts confirmed at their second hit are FPs)."""
    rng = np.random.default_rng(seed)
    real = [trajectory(frames, *rng.uniform(10, 40, 2), *rng.uniform(-8, 8, 2)) for _ in range(3)]
    ghosts = [trajectory(frames, *rng.uniform(-40, 0, 2), 0.0, 0.0) for _ in range(6)]
    world = np.stack(real + ghosts, 1)
    present = np.ones((frames, 9), bool)
    present[:, 3:] = False
    for g in range(6):
        first = 2 + 3 * g
        present[first:first + 2, 3 + g] = True
    types = np.ones(9, np.int8)
    seg = segment_from_world(world, types, noise_m=0.05, seed=seed, name=name, present=present)
    clean = segment_from_world(world[:, :3], types[:3], name=name)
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
    folder.write_segment(cluttered_segment("s0"))
    out = tmp_path / "kf.toml"
    log = tmp_path / "log.json"
    main(["tune", "--data", str(folder.root), "--out", str(out), "--keys", "lifecycle.min_hits",
          "--rounds", "1", "--log", str(log)])
    text = out.read_text()
    assert "[kf]" in text and '["state-head"]' in text and "Objective" in text
    # The search, redone here: the shipped start, then each other min_hits, kept only when it
    # beats the best so far by more than min_gain.
    start = build_tracker("kf").config
    seg = DatasetFolder(folder.root).read_segment("s0")
    objective = {h: score_config(start.replace(lifecycle=start.lifecycle.replace(min_hits=h)),
                                 [seg])[0] for h in (1, 2, 3)}
    best = start.lifecycle.min_hits
    for h in (1, 2, 3):
        if h != start.lifecycle.min_hits and objective[h] > objective[best] + 1e-4:
            best = h
    assert best != start.lifecycle.min_hits  # the search has to move to pass
    want = start.replace(lifecycle=start.lifecycle.replace(min_hits=best))
    for name in ("kf", "state-head"):
        assert build_tracker(name, out).config == want  # min_hits moved, nothing else
    trials = json.loads(log.read_text())
    assert [t["key"] for t in trials] == ["start"] + ["lifecycle.min_hits"] * 2
    assert [t["value"] for t in trials[1:]] == [h for h in (1, 2, 3) if h != start.lifecycle.min_hits]
    assert [t["objective"] for t in trials] == pytest.approx(
        [objective[start.lifecycle.min_hits]] + [objective[t["value"]] for t in trials[1:]],
        abs=1e-12)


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


# -- the same tuner on the stt tracker ---------------------------------------------------------

_needs_shipped = pytest.mark.skipif(
    not __import__("sttrack.tracking.stt", fromlist=["x"]).packaged_checkpoint_path().is_file(),
    reason="no shipped checkpoint")


def _stt_segments(frames=15):
    from sttrack.model.checkpoint import load_model
    from sttrack.tracking.stt import packaged_checkpoint_path
    from tests.training.synthetic import labelled_segment as stt_segment

    model, _ = load_model(packaged_checkpoint_path())
    return model, [stt_segment(f"t{i}", frames=frames, objects=4, seed=40 + i,
                               feature_dim=model.config.appearance_dim) for i in range(2)]


@_needs_shipped
def test_tune_stt_improves_a_bad_start():
    from sttrack.tracking.stt import STTConfig, STTTracker
    from sttrack.tracking.tuning import STT_SEARCH_SPACE

    model, segs = _stt_segments()

    def make(config):
        return STTTracker(model, config)

    bad = STTConfig(lifecycle=STTConfig().lifecycle.replace(birth_score=0.99))
    best, trials = tune(bad, segs, rounds=1, keys=["lifecycle.birth_score"],
                        space=STT_SEARCH_SPACE, make_tracker=make)
    assert isinstance(best, STTConfig) and best.lifecycle.birth_score < 0.99
    assert [t.key for t in trials] == ["start"] + ["lifecycle.birth_score"] * 4
    assert max(t.objective for t in trials) > trials[0].objective + 0.1
    assert trials[-1].objective == pytest.approx(
        score_config(STTConfig(lifecycle=bad.lifecycle.replace(birth_score=0.8)), segs,
                     make_tracker=make)[0])
    with pytest.raises(InputError, match="unknown tuning key.*two_stage"):
        tune(bad, segs, keys=["vehicle.q"], space=STT_SEARCH_SPACE, make_tracker=make)


@_needs_shipped
def test_tune_command_stt_writes_loadable_config(tmp_path):
    _, segs = _stt_segments(frames=12)
    folder = DatasetFolder(tmp_path / "dev")
    folder.write_segment(segs[0])
    out = tmp_path / "stt.toml"
    main(["tune", "--tracker", "stt", "--data", str(folder.root), "--out", str(out),
          "--keys", "score_mode", "--frames", "8", "--rounds", "1"])
    text = out.read_text()
    assert "[stt]" in text and "[kf]" not in text and "first 8 frames" in text
    from sttrack.tracking.stt import STTTracker
    from sttrack.tracking.tuning import head_segment

    tracker = build_tracker("stt", out)
    start = build_tracker("stt").config
    model = tracker.model

    def objective(mode):
        return score_config(start.replace(score_mode=mode), [head_segment(segs[0], 8)],
                            make_tracker=lambda c: STTTracker(model, c))[0]

    other = "association" if start.score_mode == "detection" else "detection"
    better = other if objective(other) > objective(start.score_mode) + 1e-4 else start.score_mode
    assert tracker.config == start.replace(score_mode=better)  # the better mode, nothing else
    assert tracker.config.align_speed_mps == (2.0, 1.0, 1.5)


@pytest.mark.parametrize(("frames", "expected"), [(5, 5), (20, 20), (50, 20)],
                         ids=["cut", "exact length", "longer than the segment"])
def test_head_segment(frames, expected):
    from sttrack.tracking.tuning import head_segment

    seg = labelled_segment("h", frames=20)
    cut = head_segment(seg, frames)
    assert len(cut) == expected
    end = seg.timestamps_micros[expected - 1]
    assert (cut.detections.timestamps_micros <= end).all()
    assert len(cut.detections) == int((seg.detections.timestamps_micros <= end).sum())
    assert len(cut.labels) == int((seg.labels.timestamps_micros <= end).sum())
