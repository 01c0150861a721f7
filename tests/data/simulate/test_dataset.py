"""simulate_dataset and the ``simulate`` command: files, schema, determinism, bad input."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import DatasetFolder
from sttrack.data.simulate import SimConfig, scene_seed, simulate_dataset, simulate_segment
from sttrack.errors import InputError


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.parquet")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def test_same_arguments_same_bytes_and_valid_schema(tmp_path):
    a = simulate_dataset(tmp_path / "a", scenes=2, frames=30, seed=5, progress=False)
    b = simulate_dataset(tmp_path / "b", scenes=2, frames=30, seed=5, progress=False, workers=2)
    assert a == b == ["sim-s5-0000", "sim-s5-0001"]
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    folder = DatasetFolder(tmp_path / "a")
    assert folder.segment_names() == a
    seg = folder.read_segment(a[0])  # full validation by the reader
    assert len(seg) == 30
    assert seg.detections.features.shape[1] == 16
    assert {"sim_object_id", "sim_false_positive", "sim_source"} <= set(seg.detections.extra)
    assert np.all(np.hypot(seg.labels.boxes[:, 0], seg.labels.boxes[:, 1]) <= 75.0)
    assert set(np.unique(seg.labels.types)) <= {1, 2, 4}
    assert not (tmp_path / "a").with_name(".a.tmp").exists()


def test_other_seed_other_names_and_data(tmp_path):
    a = simulate_dataset(tmp_path / "a", scenes=1, frames=10, seed=1, progress=False)
    b = simulate_dataset(tmp_path / "b", scenes=1, frames=10, seed=2, progress=False)
    assert set(a).isdisjoint(b)
    assert _digest(tmp_path / "a") != _digest(tmp_path / "b")


def test_profiles_share_the_world():
    seed = scene_seed(3, 0)
    strong = simulate_segment("x", seed, SimConfig.for_profile("strong", frames=20))
    weak = simulate_segment("x", seed, SimConfig.for_profile("weak", frames=20))
    np.testing.assert_array_equal(strong.labels.boxes, weak.labels.boxes)
    np.testing.assert_array_equal(strong.labels.num_lidar_points, weak.labels.num_lidar_points)
    np.testing.assert_array_equal(strong.world_from_vehicle, weak.world_from_vehicle)
    assert len(strong.detections) != len(weak.detections) or not np.array_equal(
        strong.detections.boxes, weak.detections.boxes)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        pytest.param({"scenes": 0}, "scenes", id="zero scenes"),
        pytest.param({"frames": 0}, "frames", id="zero frames"),
        pytest.param({"workers": 0}, "workers", id="zero workers"),
        pytest.param({"seed": -1}, "seed", id="negative seed"),
        pytest.param({"detector": "medium"}, "medium", id="unknown profile"),
    ],
)
def test_bad_arguments(tmp_path, kwargs, message):
    args = {"scenes": 1, "frames": 5, "progress": False, **kwargs}
    with pytest.raises(InputError, match=message):
        simulate_dataset(tmp_path / "out", **args)
    assert not (tmp_path / "out").exists()


def test_non_empty_output_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(InputError, match="not empty"):
        simulate_dataset(out, scenes=1, frames=5, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        pytest.param(["--scenes", "0"], "--scenes", id="bad scenes"),
        pytest.param(["--detector", "best"], "--detector", id="bad profile"),
        pytest.param(["--frobnicate"], "frobnicate", id="unknown flag"),
    ],
)
def test_cli_one_line_errors(tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--out", str(tmp_path / "o"), *argv])
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_cli_existing_output(tmp_path, capsys):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "f").write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "not empty" in capsys.readouterr().err


def test_cli_writes_dataset_with_config(tmp_path):
    cfg = tmp_path / "sim.toml"
    cfg.write_text('detector = "weak"\nlanes_main = 3\nframes = 6\n')
    main(["simulate", "--out", str(tmp_path / "o"), "--scenes", "1", "--quiet", "--config",
          str(cfg)])
    folder = DatasetFolder(tmp_path / "o")
    assert folder.segment_names() == ["sim-s0-0000"]
    assert len(folder.read_segment("sim-s0-0000")) == 6  # the config's frames
    main(["simulate", "--out", str(tmp_path / "p"), "--scenes", "1", "--quiet", "--config",
          str(cfg), "--frames", "4"])
    assert len(DatasetFolder(tmp_path / "p").read_segment("sim-s0-0000")) == 4


def test_config_toml_detector_overrides(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('frames = 12\n[detector]\nbase = "weak"\nclutter_per_frame = 0.5\n')
    cfg = SimConfig.from_toml(path)
    assert cfg.frames == 12
    assert cfg.detector.clutter_per_frame == 0.5
    assert cfg.detector.detect_points_50 == SimConfig.for_profile("weak").detector.detect_points_50
    path.write_text("[detector]\nclutter_per_frame = -1.0\n")
    with pytest.raises(InputError, match="non-negative"):
        SimConfig.from_toml(path)
    path.write_text("lanes_mian = 2\n")
    with pytest.raises(InputError, match="lanes_mian"):
        SimConfig.from_toml(path)
