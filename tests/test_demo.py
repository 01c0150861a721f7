from __future__ import annotations

from pathlib import Path

import pytest

from sttrack.cli import main
from sttrack.errors import InputError
from sttrack.pipeline import RUN_MARKER, staged_output
from tests import pinned


def test_staged_output_replaces_only_previous_runs(tmp_path):
    out = tmp_path / "run"
    with staged_output(out, replace_previous_run=True) as tmp:
        (tmp / "a.txt").write_text("1")
    assert (out / "a.txt").read_text() == "1" and (out / RUN_MARKER).exists()
    with staged_output(out, replace_previous_run=True) as tmp:
        (tmp / "b.txt").write_text("2")
    assert not (out / "a.txt").exists() and (out / "b.txt").exists()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "precious.txt").write_text("keep")
    with pytest.raises(InputError, match="not empty"), staged_output(other, True):
        pass
    assert (other / "precious.txt").read_text() == "keep"


def test_staging_folder_is_registered_before_it_exists(tmp_path, monkeypatch):
    """A SIGTERM between creating the staging folder and registering it left the folder behind:
    at the moment the folder is created, the SIGTERM handler must already know its name."""
    import os

    from sttrack import pipeline

    seen = []
    real_mkdir = os.mkdir

    def mkdir(path, mode=0o777, **kw):
        if Path(path).name.startswith(".run."):
            seen.append((Path(path) in pipeline._STAGING, Path(path).exists()))
        return real_mkdir(path, mode, **kw)

    monkeypatch.setattr(os, "mkdir", mkdir)
    out = tmp_path / "run"
    with staged_output(out, replace_previous_run=True) as tmp:
        assert tmp in pipeline._STAGING and tmp.is_dir() and (tmp.stat().st_mode & 0o777) == 0o700
    assert seen == [(True, False)]
    assert pipeline._STAGING == [] and out.is_dir()


def test_failed_run_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError), staged_output(out, replace_previous_run=True) as tmp:
        (tmp / "half.txt").write_text("x")
        raise RuntimeError("boom")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_demo_baselines_tables_and_report(tmp_path, capsys):
    out = tmp_path / "demo"
    results = pinned.run_demo(out)
    printed = capsys.readouterr().out
    assert "Table I" in printed and "Table II" in printed
    assert "kf" in printed and "state-head" in printed
    pins = pinned.load_pins()["demo"]
    assert pins["args"] == list(pinned.DEMO_ARGS)
    for name, result in results.items():
        assert result["level"] == 2 and "vehicle" in result["classes"]
        # deterministic: the pinned figures of `python -m tests.pinned` (a band let bugs through)
        moved = pinned.differences(pinned.figures_of(result), pins["trackers"][name])
        assert not moved, f"{name}: " + "; ".join(moved)
        assert f"{100 * result['classes']['vehicle']['mota']:.1f}" in printed  # Table I shows it
    report = (out / "report" / "report.md").read_text()
    assert "Setup" in report and "bev_kf.png" in report
    assert (out / "report" / "bev_state-head.png").stat().st_size > 10_000


def test_demo_rejects_unknown_tracker(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["demo", "--out", str(tmp_path / "d"), "--trackers", "kf,nope"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "unknown tracker(s) nope" in err and err.count("\n") == 1
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
def test_demo_all_trackers_with_shipped_checkpoint(tmp_path, capsys):
    out = tmp_path / "demo"
    main(["demo", "--out", str(out), "--scenes", "2", "--frames", "80"])
    printed = capsys.readouterr().out
    assert "stt" in printed
    assert (out / "eval" / "stt.json").exists()
