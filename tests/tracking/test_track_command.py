"""``sttrack track`` and the runner: files, --stats, errors as one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import read_tracks_folder
from sttrack.tracking.base import track_folder
from sttrack.tracking.kalman import KalmanConfig, to_toml


@pytest.mark.parametrize("tracker", ["kf", "state-head"])
def test_track_command_writes_tracks_and_stats(tiny_dataset, tmp_path, tracker):
    out = tmp_path / "tracks"
    stats = tmp_path / "stats.json"
    # the dataclass defaults, so that the expectations do not move with the shipped tuning
    config = tmp_path / "defaults.toml"
    defaults = KalmanConfig().to_dict()
    config.write_text(to_toml({"kf": defaults, "state-head": defaults}))
    main(["track", "--data", str(tiny_dataset), "--tracker", tracker, "--out", str(out),
          "--stats", str(stats), "--config", str(config)])
    tables = read_tracks_folder(out)
    assert sorted(tables) == ["seg0", "seg1"]
    data = json.loads(stats.read_text())
    assert set(data) == {"frames", "step_ms_p50", "step_ms_p99"}
    assert data["frames"] == 3 + 4
    assert 0.0 < data["step_ms_p50"] <= data["step_ms_p99"]
    # each tiny segment has a car and a pedestrian detected every frame: two tracks per frame
    assert len(tables["seg1"]) == 2 * 4
    assert len(set(tables["seg1"].object_ids)) == 2
    np.testing.assert_allclose(tables["seg1"].boxes[:2, :2], [[10.05, 2.05], [5.05, -2.95]],
                               atol=1e-9)


def test_workers_give_the_same_bytes(tiny_dataset, tmp_path):
    s1 = track_folder(tiny_dataset, tmp_path / "a", "kf", workers=1, progress=False)
    s2 = track_folder(tiny_dataset, tmp_path / "b", "kf", workers=2, progress=False)
    assert s1["frames"] == s2["frames"] == 7
    for name in ("seg0", "seg1"):
        a = (tmp_path / "a" / f"{name}.parquet").read_bytes()
        b = (tmp_path / "b" / f"{name}.parquet").read_bytes()
        assert a == b


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tracker", "kf", "--data", "{missing}"], "dataset folder not found"),
        (["--tracker", "kf", "--config", "{bad_toml}"], "unknown key"),
        (["--tracker", "kf", "--config", "{missing}"], "config file not found"),
        (["--tracker", "stt", "--checkpoint", "{garbage}"], "not a readable STT checkpoint"),
    ],
    ids=["missing data", "typo in config", "missing config", "corrupt checkpoint"],
)
def test_track_errors_are_one_line(tiny_dataset, tmp_path, capsys, args, message):
    bad = tmp_path / "bad.toml"
    bad.write_text("[kf]\nhigh_scor = 0.3\n")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    args = [a.format(missing=tmp_path / "nope", bad_toml=bad, garbage=garbage) for a in args]
    if "--data" not in args:
        args += ["--data", str(tiny_dataset)]
    with pytest.raises(SystemExit) as exc:
        main(["track", *args, "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing is left behind by a command that failed


def test_track_help(capsys):
    main(["track", "--help"])
    assert "--stats" in capsys.readouterr().out
