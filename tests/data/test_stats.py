"""sttrack.data.stats and the ``stats`` command, on hand-made data with known answers."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder
from sttrack.data.schema import TableKind
from sttrack.data.stats import compute_stats, format_stats, stats_of_segments
from tests.conftest import tiny_segment


def test_tiny_dataset_known_numbers(tiny_dataset):
    # two segments (3 + 4 frames), each frame: a static car (100 points) and a static pedestrian
    # (3 points: LEVEL_2), detected by boxes offset by 0.05 in every column
    out = compute_stats(tiny_dataset)
    assert out["segments"] == 2 and out["frames"] == 7
    assert out["detections_per_frame"] == pytest.approx(2.0)
    car = out["classes"]["vehicle"]
    ped = out["classes"]["pedestrian"]
    assert "cyclist" not in out["classes"]
    assert car["gt"]["boxes_per_frame"] == pytest.approx(1.0)
    assert car["gt"]["static_fraction"] == 1.0
    assert car["gt"]["level2_fraction"] == 0.0
    assert ped["gt"]["level2_fraction"] == 1.0
    assert car["detector"]["recall_level1"] == 1.0
    assert math.isnan(ped["detector"]["recall_level1"])  # no LEVEL_1 pedestrian
    assert ped["detector"]["recall_level2"] == 1.0
    assert car["detector"]["recall_by_range"]["0-30m"]["all"] == 1.0
    assert car["detector"]["recall_by_range"]["30-50m"]["num_gt"] == 0
    assert car["detector"]["fp_per_frame"]["score>=0.5"] == 0.0
    assert out["overall"]["false_fraction_score_0.5"] == 0.0
    # centre offset (0.05, 0.05) -> error 0.0707 m for every pair (IoU pairing, no sim ids)
    assert car["detector"]["center_error_m"]["mean"] == pytest.approx(0.05 * math.sqrt(2))
    assert car["detector"]["heading_flip_rate"] == 0.0
    assert car["gt"]["fd_speed_error_median_mps"] == pytest.approx(10.0)  # ego moves, labels say 0
    table = car["detector"]["score_vs_iou"]
    assert sum(r["count"] for r in table) == 7
    assert table[-1]["count"] == 7 and table[-1]["true_fraction"] == 1.0
    text = format_stats(out)
    assert "recall LEVEL_1" in text and "vehicle" in text


def test_false_positive_and_miss_counts():
    seg = tiny_segment("s", frames=2)
    det = seg.detections
    # frame 0: move the car detection 3 m away (a FP and a miss); add a clutter box at 60 m
    boxes = det.boxes.copy()
    boxes[0, 0] += 3.0
    extra = np.array([[60.0, 0.0, 1.0, 4.0, 2.0, 1.5, 0.0]])
    new = BoxTable.from_columns(
        TableKind.DETECTIONS, np.concatenate([det.timestamps_micros, det.timestamps_micros[:1]]),
        np.concatenate([boxes, extra]), np.concatenate([det.types, [1]]),
        scores=np.concatenate([det.scores, [0.4]]), features=np.concatenate(
            [det.features, np.zeros((1, det.features.shape[1]), np.float32)]))
    out = stats_of_segments([dataclasses.replace(seg, detections=new)])
    car = out["classes"]["vehicle"]["detector"]
    assert car["recall_level2"] == pytest.approx(0.5)
    assert car["fp_per_frame"]["score>=0"] == pytest.approx(1.0)  # 2 FPs over 2 frames
    assert car["fp_per_frame"]["score>=0.5"] == pytest.approx(0.5)
    assert car["false_fraction_score_0.5"] == pytest.approx(0.5)


def test_motion_consistency_detects_wrong_speed_labels():
    seg = tiny_segment("s", frames=5)
    # the ego moves 1 m per frame along x in the world and the objects are static in the
    # vehicle frame: they move at 10 m/s in the world, but the labels say 0
    out = stats_of_segments([seg])
    assert out["classes"]["vehicle"]["gt"]["fd_speed_error_median_mps"] == pytest.approx(10.0)


def test_cli_prints_tables_and_writes_json(tiny_dataset, tmp_path, capsys):
    path = tmp_path / "s.json"
    main(["stats", "--data", str(tiny_dataset), "--json", str(path), "--quiet"])
    printed = capsys.readouterr().out
    assert "ground truth" in printed and "score vs IoU" in printed
    data = json.loads(path.read_text())
    assert data["classes"]["vehicle"]["detector"]["recall_level1"] == 1.0


@pytest.mark.parametrize("make", [
    pytest.param(lambda p: p / "missing", id="missing folder"),
    pytest.param(lambda p: (p / "empty").mkdir() or p / "empty", id="not a dataset folder"),
])
def test_cli_bad_data_one_line(tmp_path, capsys, make):
    with pytest.raises(SystemExit) as exc:
        main(["stats", "--data", str(make(tmp_path))])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_unlabelled_dataset_is_refused(tmp_path, capsys):
    seg = tiny_segment("s")
    DatasetFolder(tmp_path / "d").write_segment(dataclasses.replace(seg, labels=None))
    with pytest.raises(SystemExit) as exc:
        main(["stats", "--data", str(tmp_path / "d")])
    assert exc.value.code == 2
    assert "labels" in capsys.readouterr().err
