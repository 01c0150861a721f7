"""``sttrack view`` on the command line: outputs, and bad input as one line with nothing written."""

from __future__ import annotations

import shutil

import pytest

from sttrack.cli import main
from sttrack.view.html import read_replay


def run(args):
    return main(["view", *args])


def fail(capsys, args) -> str:
    with pytest.raises(SystemExit) as exc:
        run(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("sttrack: error: ") and err.count("\n") == 1, err
    return err


@pytest.mark.filterwarnings("ignore:.*repeat an object_id")
def test_writes_html_and_mcap_per_segment(sim_run, tmp_path, capsys):
    out = tmp_path / "out"
    run(["--data", str(sim_run["data"]), "--tracks", f"kf={sim_run['kf']}",
         "--tracks", str(sim_run["sh"]), "--out", str(out), "--frames", ":20"])
    printed = capsys.readouterr().out.split()
    names = ["seg-a.html", "seg-a.mcap", "seg-b.html", "seg-b.mcap"]
    assert [p.rsplit("/", 1)[-1] for p in printed] == names
    assert sorted(p.name for p in out.iterdir()) == names  # no temporary file left
    manifest, _ = read_replay(out / "seg-b.html")
    assert [layer["label"] for layer in manifest["layers"]] == ["ground truth", "detections",
                                                                 "kf", "sh"]
    assert manifest["numFrames"] == 20


def test_format_and_unlabelled_data(sim_run, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(sim_run["data"], data, ignore=shutil.ignore_patterns("labels"))
    run(["--data", str(data), "--tracks", f"kf={sim_run['kf']}", "--segment", "seg-a",
         "--out", str(tmp_path / "out"), "--format", "html", "--frames", "3"])
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["seg-a.html"]
    manifest, arrays = read_replay(tmp_path / "out" / "seg-a.html")
    assert [layer["key"] for layer in manifest["layers"]] == ["det", "trk0"]
    assert "trk0.status" not in arrays and manifest["numFrames"] == 1


@pytest.mark.parametrize("case", ["tracks segment the dataset lacks", "unknown segment",
                                  "frame range past the end", "empty frame range",
                                  "frame range empty for one segment", "malformed frame range",
                                  "missing tracks folder", "repeated tracker name",
                                  "unknown format", "output folder not empty"])
def test_bad_input_is_one_line_and_writes_nothing(sim_run, tmp_path, capsys, case):
    tracks = tmp_path / "kf"
    shutil.copytree(sim_run["kf"], tracks)
    base = ["--data", str(sim_run["data"]), "--tracks", f"kf={tracks}", "--out",
            str(tmp_path / "out")]
    if case == "tracks segment the dataset lacks":
        shutil.copy(tracks / "seg-a.parquet", tracks / "seg-zz.parquet")
        err = fail(capsys, base)
        assert "'seg-zz'" in err and "seg-zz.parquet" in err and "lacks" in err
    elif case == "unknown segment":
        err = fail(capsys, [*base, "--segment", "seg-a", "--segment", "nope"])
        assert "--segment" in err and "'nope'" in err
    elif case == "frame range past the end":
        err = fail(capsys, [*base, "--segment", "seg-a", "--frames", "100:200"])
        assert "--frames" in err and "100:200" in err and "'seg-a'" in err and "40 frames" in err
    elif case == "empty frame range":
        err = fail(capsys, [*base, "--frames", "10:10"])
        assert "--frames" in err and "empty" in err
    elif case == "frame range empty for one segment":
        # seg-a has 40 frames, seg-b 30: nothing is written for seg-a either.
        err = fail(capsys, [*base, "--frames", "32:40"])
        assert "'seg-b'" in err and "30 frames" in err
    elif case == "malformed frame range":
        err = fail(capsys, [*base, "--frames", "a:b"])
        assert "--frames" in err and "'a:b'" in err
    elif case == "missing tracks folder":
        err = fail(capsys, [*base[:2], "--tracks", f"kf={tmp_path / 'nope'}", *base[4:]])
        assert "tracks folder not found" in err and "nope" in err
    elif case == "repeated tracker name":
        err = fail(capsys, [*base, "--tracks", f"kf={tracks}"])
        assert "--tracks" in err and "'kf'" in err
    elif case == "unknown format":
        err = fail(capsys, [*base, "--format", "html,png"])
        assert "--format" in err and "png" in err
    else:
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "mine.txt").write_text("keep")
        err = fail(capsys, base)
        assert "not empty" in err and "out" in err
        assert [p.name for p in (tmp_path / "out").iterdir()] == ["mine.txt"]
        return
    out = tmp_path / "out"
    assert not out.exists() or not any(out.iterdir())
