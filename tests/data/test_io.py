from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sttrack.data.io import DatasetFolder, read_table
from sttrack.data.schema import TableKind, schema_for
from sttrack.errors import InputError
from tests.conftest import tiny_segment


def test_round_trip_keeps_values_nulls_and_exact_schema(tiny_dataset):
    folder = DatasetFolder(tiny_dataset)
    assert folder.segment_names() == ["seg0", "seg1"]
    seg = folder.read_segment("seg0")
    ref = tiny_segment("seg0")
    np.testing.assert_array_equal(seg.timestamps_micros, ref.timestamps_micros)
    np.testing.assert_allclose(seg.world_from_vehicle, ref.world_from_vehicle)
    np.testing.assert_allclose(seg.detections.boxes, ref.detections.boxes)
    assert np.isnan(seg.detections.speed[0, 0]) and not np.isnan(seg.detections.speed[1, 0])
    assert seg.detections.feature_valid.tolist() == [True, False, True, True, True, True]
    np.testing.assert_array_equal(seg.labels.object_ids, ref.labels.object_ids)
    for kind in (TableKind.LABELS, TableKind.DETECTIONS, TableKind.POSES):
        schema = pq.read_schema(folder.path(kind, "seg0"))
        expected = schema_for(kind, 4)
        assert schema.names == expected.names
        assert [f.type for f in schema] == [f.type for f in expected]


def test_frames_are_yielded_in_order_with_their_rows(tiny_dataset):
    seg = DatasetFolder(tiny_dataset).read_segment("seg1")
    frames = list(seg.frames())
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert all(len(f.detections) == 2 and len(f.labels) == 2 for f in frames)
    assert frames[2].timestamp_micros == seg.timestamps_micros[2]


def _corrupt(path, column, row, value):
    table = pq.read_table(path)
    values = table.column(column).to_pylist()
    values[row] = value
    idx = table.column_names.index(column)
    table = table.set_column(idx, table.schema.field(idx), pa.array(values, table.schema.field(idx).type))
    pq.write_table(table, path)


@pytest.mark.parametrize(
    ("kind", "column", "row", "value", "message"),
    [
        pytest.param(TableKind.DETECTIONS, "center_x", 3, float("nan"), "non-finite", id="nan box"),
        pytest.param(TableKind.LABELS, "width", 2, -1.0, "non-positive size", id="negative size"),
        pytest.param(TableKind.LABELS, "length", 0, 0.0, "non-positive size", id="zero size"),
        pytest.param(TableKind.DETECTIONS, "timestamp_micros", 4, 0, "not sorted", id="unsorted"),
        pytest.param(TableKind.DETECTIONS, "score", 0, 1.5, r"outside \[0, 1\]", id="score > 1"),
        pytest.param(TableKind.DETECTIONS, "type", 0, 9, "unknown object type", id="unknown type"),
        pytest.param(TableKind.DETECTIONS, "segment", 1, "other", "differs", id="wrong segment"),
    ],
)
def test_bad_values_name_file_column_and_row(tiny_dataset, kind, column, row, value, message):
    folder = DatasetFolder(tiny_dataset)
    path = folder.path(kind, "seg0")
    _corrupt(path, column, row, value)
    with pytest.raises(InputError, match=message) as info:
        folder.read_segment("seg0")
    assert info.value.path == str(path)
    assert info.value.column == column
    assert info.value.row == row


def test_label_ids_are_unique_within_a_class_and_frame(tiny_dataset):
    folder = DatasetFolder(tiny_dataset)
    path = folder.path(TableKind.LABELS, "seg0")
    # Row 1 is frame 0's pedestrian: the id of frame 0's vehicle on it is another object.
    _corrupt(path, "object_id", 1, "car")
    assert folder.read_segment("seg0").labels.object_ids[:2].tolist() == ["car", "car"]
    _corrupt(path, "type", 1, 1)  # now two vehicles "car" in frame 0
    with pytest.raises(InputError, match="duplicate object_id 'car' within type 1") as info:
        folder.read_segment("seg0")
    assert (info.value.path, info.value.column, info.value.row) == (str(path), "object_id", 1)


def test_missing_column_and_unreadable_file(tiny_dataset):
    folder = DatasetFolder(tiny_dataset)
    path = folder.path(TableKind.DETECTIONS, "seg0")
    pq.write_table(pq.read_table(path).drop_columns(["score"]), path)
    with pytest.raises(InputError, match="missing column") as info:
        read_table(path, TableKind.DETECTIONS)
    assert info.value.column == "score"
    path.write_bytes(b"not parquet")
    with pytest.raises(InputError, match="not a readable Parquet"):
        read_table(path, TableKind.DETECTIONS)


def test_missing_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        DatasetFolder(tmp_path / "nope").segment_names()


def test_take_by_mask_equals_take_by_rows_and_checks_the_mask_length():
    labels = tiny_segment("seg0", frames=4).labels
    mask = np.array([True, False, False, True, True, False, False, True])
    by_mask, by_rows = labels.take(mask), labels.take(np.flatnonzero(mask))
    for field in ("timestamps_micros", "boxes", "types", "speed", "object_ids",
                  "num_lidar_points", "difficulty"):
        np.testing.assert_array_equal(getattr(by_mask, field), getattr(by_rows, field))
    assert by_mask.object_ids.tolist() == ["car", "ped", "car", "ped"]
    with pytest.raises(IndexError):
        labels.take(mask[:-1])
