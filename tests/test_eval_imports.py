"""``sttrack eval`` start-up: the modules it must not import (issue 14, item 3).

Evaluation needs neither a model nor a data-frame library. Importing torch costs ~1 s, pandas
~0.2-0.3 CPU s and ``pyarrow.compute`` ~0.08 CPU s per process, a large share of a small
evaluation (benchmarks/RESULTS.md, evaluation section). pyarrow imports pandas behind the scenes
on the first ``to_numpy()`` / ``np.asarray()`` of an Arrow array, ``pa.array()`` or ``pa.scalar()``,
and ``pyarrow.compute`` on ``cast``, ``is_null``, ``dictionary_encode`` or ``flatten``; the readers
use :mod:`sttrack.data.arrow_numpy` instead. The data here has what sends a reader down each
conversion path: null motion values, string and float ``sim_`` columns.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sttrack.data.io import BoxTable, DatasetFolder, Segment, write_table
from sttrack.data.schema import TableKind
from tests.conftest import tiny_segment

RUN_AND_LIST_MODULES = """
import json, sys
from sttrack.cli import main
main(sys.argv[1:])
print(json.dumps(sorted(sys.modules)))
"""


@pytest.fixture()
def folders(tmp_path):
    """A dataset folder (labels with ``sim_`` columns) and a tracks folder with null speeds."""
    data = DatasetFolder(tmp_path / "data")
    tracks_dir = tmp_path / "tracks"
    for name, frames in (("seg0", 3), ("seg1", 4)):
        seg = tiny_segment(name, frames=frames)
        labels = seg.labels
        assert labels is not None
        n = len(labels)
        extra = {"sim_true_speed_x": np.linspace(0.0, 1.0, n),
                 "sim_source": np.array(["lane"] * n, dtype=object)}
        labels = BoxTable.from_columns(
            TableKind.LABELS, labels.timestamps_micros, labels.boxes, labels.types,
            speed=labels.speed, accel=labels.accel, object_ids=labels.object_ids,
            num_lidar_points=labels.num_lidar_points, extra=extra)
        data.write_segment(Segment(seg.name, seg.timestamps_micros, seg.world_from_vehicle,
                                   seg.detections, labels))
        speed = labels.speed.copy()
        speed[::2] = np.nan  # null speed_x / speed_y in the tracks file
        tracks = BoxTable.from_columns(
            TableKind.TRACKS, labels.timestamps_micros, labels.boxes + 0.05, labels.types,
            speed=speed, accel=labels.accel, object_ids=[f"t-{i}" for i in labels.object_ids],
            scores=np.linspace(0.2, 0.9, n).astype(np.float32))
        write_table(tracks_dir / f"{name}.parquet", TableKind.TRACKS, name, tracks)
    return data.root, tracks_dir


def test_eval_imports_neither_pandas_nor_torch(folders, tmp_path):
    data, tracks = folders
    out_json = tmp_path / "metrics.json"
    proc = subprocess.run(
        [sys.executable, "-c", RUN_AND_LIST_MODULES, "eval", "--data", str(data), "--tracks",
         str(tracks), "--no-progress", "--json", str(out_json)],
        capture_output=True, text=True, check=True)
    modules = set(json.loads(proc.stdout.strip().splitlines()[-1]))
    # The run did evaluate, reading every table through the readers.
    assert {"sttrack.metrics.evaluate", "sttrack.data.io", "pyarrow.parquet"} <= modules
    assert set(json.loads(out_json.read_text())["classes"]) == {"vehicle", "pedestrian"}
    imported = sorted(m for m in modules if m.split(".")[0] in ("pandas", "torch")
                      or m.split(".")[:2] == ["pyarrow", "compute"])
    assert not imported, f"sttrack eval imported {imported[:5]} (see this module's docstring)"


@pytest.mark.parametrize(("user_value", "during"), [(None, "1"), ("3", "3")],
                         ids=["unset: one BLAS thread", "set by the user: kept"])
def test_eval_runs_with_one_blas_thread_and_restores_the_environment(
        folders, monkeypatch, capsys, user_value, during):
    """OpenBLAS reads the variable when numpy / scipy load it; ``main`` in a caller's process
    must leave that process's environment as it found it."""
    import sttrack.metrics
    from sttrack.cli import main
    from sttrack.commands.evaluate import BLAS_THREADS_VARIABLE

    if user_value is None:
        monkeypatch.delenv(BLAS_THREADS_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(BLAS_THREADS_VARIABLE, user_value)
    seen = []
    real = sttrack.metrics.evaluate_folder

    def spy(*args, **kwargs):
        seen.append(os.environ.get(BLAS_THREADS_VARIABLE))
        return real(*args, **kwargs)

    monkeypatch.setattr(sttrack.metrics, "evaluate_folder", spy)
    data, tracks = folders
    assert main(["eval", "--data", str(data), "--tracks", str(tracks), "--no-progress"]) is None
    assert "MOTA" in capsys.readouterr().out
    assert seen == [during]
    assert os.environ.get(BLAS_THREADS_VARIABLE) == user_value
