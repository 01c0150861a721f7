"""``sttrack eval`` end to end on tiny folders, including every bad-input rule."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder, write_table
from sttrack.data.schema import TableKind
from sttrack.metrics import evaluate_folder


def _tracks_from_labels(labels: BoxTable, **changes) -> BoxTable:
    t = BoxTable.from_columns(TableKind.TRACKS, labels.timestamps_micros, labels.boxes,
                              labels.types, speed=labels.speed, accel=labels.accel,
                              object_ids=[f"trk-{i}" for i in labels.object_ids],
                              scores=np.full(len(labels), 0.8, np.float32))
    return dataclasses.replace(t, **changes)


@pytest.fixture()
def folders(tiny_dataset, tmp_path):
    data = DatasetFolder(tiny_dataset)
    tracks = tmp_path / "tracks"
    for name in data.segment_names():
        seg = data.read_segment(name)
        write_table(tracks / f"{name}.parquet", TableKind.TRACKS, name,
                    _tracks_from_labels(seg.labels))
    return data, tracks


def _eval(capsys, data, tracks, *extra):
    try:
        code = main(["eval", "--data", str(data.root), "--tracks", str(tracks), "--no-progress",
                     *extra])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_eval_writes_design_json_and_tables(folders, capsys, tmp_path):
    data, tracks = folders
    path = tmp_path / "m.json"
    code, out, _ = _eval(capsys, data, tracks, "--json", str(path))
    assert code is None
    result = json.loads(path.read_text())
    assert result["level"] == 2
    assert set(result["classes"]) == {"vehicle", "pedestrian"}
    car = result["classes"]["vehicle"]
    assert car["num_objects_gt"] == 7 and car["mota"] == 1.0 and car["idf1"] == 1.0
    assert "Table I" in out and "Table II" in out and "vehicle" in out
    # Level 1 drops the 3-point pedestrian gts only when they are unmatched: here all match.
    code, _, _ = _eval(capsys, data, tracks, "--json", str(path), "--level", "1")
    assert json.loads(path.read_text())["classes"]["pedestrian"]["num_objects_gt"] == 7


def test_ranges_option_prints_each_bin(folders, capsys):
    data, tracks = folders
    code, out, _ = _eval(capsys, data, tracks, "--ranges")
    assert code is None
    assert "Range 0-30 m" in out and "Range 30-50 m" in out and "Range 50+ m" in out
    near = out.split("Range 0-30 m")[1].split("Range 30-50 m")[0]
    assert "vehicle" in near and "100.0" in near
    assert "no ground truth" in out.split("Range 30-50 m")[1]


def test_eval_is_deterministic_and_workers_agree(folders, capsys, tmp_path):
    data, tracks = folders
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    _eval(capsys, data, tracks, "--json", str(a))
    _eval(capsys, data, tracks, "--json", str(b), "--workers", "2")
    assert a.read_bytes() == b.read_bytes()


def test_missing_tracks_file_warns_once_and_counts_misses(folders, capsys, tmp_path):
    data, tracks = folders
    (tracks / "seg1.parquet").unlink()
    path = tmp_path / "m.json"
    code, _, err = _eval(capsys, data, tracks, "--json", str(path))
    assert code is None
    assert err.count("warning") == 1 and "seg1" in err
    car = json.loads(path.read_text())["classes"]["vehicle"]
    assert car["miss"] == pytest.approx(4 / 7)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_repeated_track_ids_warn_with_their_count(folders, capsys, tmp_path, workers):
    data, tracks = folders
    seg = data.read_segment("seg0")
    trk = _tracks_from_labels(seg.labels)
    # Per-class numbering: vehicle "0" and pedestrian "0" in every frame are two objects.
    per_class = dataclasses.replace(trk, object_ids=np.array(["0"] * len(trk), dtype=object))
    write_table(tracks / "seg0.parquet", TableKind.TRACKS, "seg0", per_class)
    path = tmp_path / "m.json"
    code, _, err = _eval(capsys, data, tracks, "--json", str(path), "--workers", workers)
    assert code is None and err == ""
    assert json.loads(path.read_text())["classes"]["pedestrian"]["mota"] == 1.0
    # A repeated id within a class and frame: two extra rows in frames 0 and 2 of seg0, one in
    # frame 0 of seg1. They are used nowhere here (the first rows match at every cutoff).
    again = per_class.take(np.array([0, 0, 1, 2, 3, 4, 4, 5]))
    write_table(tracks / "seg0.parquet", TableKind.TRACKS, "seg0", again)
    seg1 = _tracks_from_labels(data.read_segment("seg1").labels)
    write_table(tracks / "seg1.parquet", TableKind.TRACKS, "seg1", seg1.take(np.r_[0, 0:len(seg1)]))
    code, _, err = _eval(capsys, data, tracks, "--json", str(path), "--workers", workers)
    assert code is None
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sttrack: warning: 3 track row(s) in 2 "
                                                   "segment(s)")
    assert "seg0: 2, seg1: 1" in lines[0]
    assert json.loads(path.read_text())["classes"]["vehicle"]["mota"] == 1.0


def _write_raw(path, table: pa.Table):
    pq.write_table(table, path)


BAD = [
    ("tracks for a segment absent from the labels", "extra", "no labels"),
    ("nan box", "nan", "column 'center_y', row 1"),
    ("inf box", "inf", "column 'height', row 0"),
    ("score above 1", "score", "column 'score', row 2"),
    ("tracks file not in the schema", "schema", "column 'segment'"),
    ("duplicate gt ids", "dup_gt", "column 'object_id'"),
    ("track timestamp not a frame", "ts", "column 'timestamp_micros', row 0"),
    ("a folder without tracks files (e.g. the dataset folder)", "no_files", "no <segment>.parquet"),
]


@pytest.mark.parametrize(("kind", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_error(folders, capsys, kind, message):
    data, tracks = folders
    seg = data.read_segment("seg0")
    trk = _tracks_from_labels(seg.labels)
    target = tracks / "seg0.parquet"
    if kind == "extra":
        target = tracks / "elsewhere.parquet"
        write_table(target, TableKind.TRACKS, "elsewhere", trk)
    elif kind in ("nan", "inf"):
        boxes = trk.boxes.copy()
        if kind == "nan":
            boxes[1, 1] = np.nan
        else:
            boxes[0, 5] = np.inf
        write_table(target, TableKind.TRACKS, "seg0", dataclasses.replace(trk, boxes=boxes))
    elif kind == "score":
        scores = trk.scores.copy()
        scores[2] = 1.5
        write_table(target, TableKind.TRACKS, "seg0", dataclasses.replace(trk, scores=scores))
    elif kind == "schema":
        _write_raw(target, pa.table({"foo": [1, 2]}))
    elif kind == "dup_gt":
        lab = seg.labels
        ids = lab.object_ids.copy()
        types = lab.types.copy()
        ids[1], types[1] = ids[0], types[0]  # two vehicles with one id in the first frame
        write_table(data.path(TableKind.LABELS, "seg0"), TableKind.LABELS, "seg0",
                    dataclasses.replace(lab, object_ids=ids, types=types))
    elif kind == "no_files":
        for f in tracks.glob("*.parquet"):
            f.unlink()
    elif kind == "ts":
        write_table(target, TableKind.TRACKS, "seg0", dataclasses.replace(
            trk, timestamps_micros=trk.timestamps_micros + 1))
    code, out, err = _eval(capsys, data, tracks)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sttrack: error:")
    assert message in lines[0]
    assert "Traceback" not in err


def test_library_folder_api_matches_cli(folders, capsys, tmp_path):
    data, tracks = folders
    path = tmp_path / "m.json"
    _eval(capsys, data, tracks, "--json", str(path))
    result = evaluate_folder(data.root, tracks, progress=False)
    assert json.loads(path.read_text()) == json.loads(json.dumps(result.to_json()))
    assert result.num_segments == 2


@pytest.mark.parametrize("workers", [1, 2], ids=["in process", "two workers"])
def test_second_pass_rereads_beyond_the_cache_bound(folders, monkeypatch, workers):
    """Pass 2 takes the segments pass 1 kept and re-reads the others. The tracks files are
    deleted between the passes, so a kept segment keeps its IDF1 counts and a re-read one has
    no tracks left: a cache that ignores its bound (or keeps nothing) fails."""
    import importlib

    evaluate_module = importlib.import_module("sttrack.metrics.evaluate")
    data, tracks = folders
    reference = evaluate_folder(data.root, tracks, progress=False, workers=workers)
    assert reference.identity[:2, 0].min() > 0  # IDTP of vehicles and pedestrians
    saved = {p: p.read_bytes() for p in tracks.glob("*.parquet")}
    best_cutoffs = evaluate_module.EvalResult.best_cutoffs

    def delete_tracks_then_best_cutoffs(self):
        for p in saved:
            p.unlink(missing_ok=True)
        return best_cutoffs(self)

    def run(cache_bytes):
        with monkeypatch.context() as m:
            m.setattr(evaluate_module, "CACHE_BYTES", cache_bytes)
            m.setattr(evaluate_module.EvalResult, "best_cutoffs", delete_tracks_then_best_cutoffs)
            result = evaluate_folder(data.root, tracks, progress=False, workers=workers)
        for p, content in saved.items():
            p.write_bytes(content)
        assert np.array_equal(result.clear, reference.clear)
        assert result.identity_cutoffs == reference.identity_cutoffs
        return result

    config = reference.config
    seg0, _ = evaluate_module._load_sequences("seg0", str(data.root), str(tracks), 2, config)
    seg0_alone = evaluate_module._segment_result(seg0, 2, config, reference.identity_cutoffs,
                                                 clear=False)
    assert np.array_equal(run(evaluate_module.CACHE_BYTES).identity, reference.identity)
    nothing = run(0).identity
    assert nothing[:, 0].max() == 0 and nothing[:, 2].max() == 0  # no IDTP, no IDFP
    assert np.array_equal(nothing[:, 1], reference.identity[:, 0] + reference.identity[:, 1])
    only_seg0 = run(evaluate_module._sequences_nbytes(seg0)).identity
    assert np.array_equal(only_seg0[:, [0, 2]], seg0_alone.identity[:, [0, 2]])
    assert np.array_equal(only_seg0[:, 1], nothing[:, 1] - seg0_alone.identity[:, 0])


def test_eval_does_not_import_torch(folders):
    """``sttrack eval`` needs no model: importing torch would add ~1 s to every evaluation.

    (tests/test_eval_imports.py also keeps pandas and pyarrow.compute out.)
    """
    import subprocess
    import sys

    data, tracks = folders
    code = ("import sys; from sttrack.cli import main\n"
            f"main(['eval', '--data', {str(data.root)!r}, '--tracks', {str(tracks)!r}, "
            "'--no-progress'])\n"
            "print('torch' in sys.modules, 'sttrack.model' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False False"


def test_help(capsys):
    assert main(["eval", "--help"]) is None
    out = capsys.readouterr().out
    assert "--tracks" in out and "--workers" in out and "--json" in out
