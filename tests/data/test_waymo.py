from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from google.protobuf import descriptor_pb2

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder, read_tracks_folder, write_table
from sttrack.data.schema import TableKind, schema_for
from sttrack.data.waymo import (
    IdentityPosesWarning,
    encode_objects,
    export_waymo,
    import_waymo,
    read_objects,
    write_objects,
)
from sttrack.data.waymo import proto as wproto
from sttrack.errors import InputError
from sttrack.geometry.transforms import make_pose
from tests.data import waymo_fixtures as fx

PROTO_TEXT = Path(wproto.__file__).with_name("wod_v1.proto")
T0 = 1_550_000_000_000_000  # WOD-like timestamps (need 7-byte varints)

# segA: 4 frames, frame 2 has neither boxes nor detections; segB: 2 frames.
SEG_TS = {"segA": [T0 + k * 100_000 for k in range(4)], "segB": [T0 + 5_000_000, T0 + 5_100_000]}
CAR = dict(x=12.5, y=-3.25, z=0.9, length=4.6, width=1.9, height=1.55, heading=0.3, type=1,
           points=250, difficulty=1, vx=3.0, vy=0.5, ax=0.25, ay=-0.125)
PED = dict(x=-6.0, y=8.0, z=1.0, length=0.7, width=0.6, height=1.8, heading=-2.0, type=2,
           points=4, difficulty=2)  # speed and acceleration null
CYC = dict(x=30.0, y=1.0, z=1.1, length=1.9, width=0.7, height=1.7, heading=3.5, type=4, points=40,
           difficulty=0, vx=5.0, vy=0.0, ax=None, ay=None)


def _poses(segment: str) -> np.ndarray:
    n = len(SEG_TS[segment])
    return np.stack([make_pose(100.0 + 2.0 * k, -50.0 + 0.5 * k, 0.4 + 0.05 * k, z_m=0.3)
                     for k in range(n)])


@pytest.fixture()
def wod_v2(tmp_path) -> Path:
    root = tmp_path / "wod"
    ta, tb = SEG_TS["segA"], SEG_TS["segB"]
    fx.write_lidar_box(root / "lidar_box" / "segA.parquet", "segA", [
        {**CAR, "ts": ta[0], "id": "car1"}, {**PED, "ts": ta[0], "id": "ped1"},
        {**CAR, "ts": ta[1], "id": "car1", "x": 13.0}, {**PED, "ts": ta[1], "id": "ped1"},
        {**CAR, "ts": ta[3], "id": "car1", "x": 14.0},
    ])
    fx.write_lidar_box(root / "lidar_box" / "segB.parquet", "segB", [
        {**CYC, "ts": tb[1], "id": "cyc1"},
    ])
    for seg in SEG_TS:
        fx.write_vehicle_pose(root / "vehicle_pose" / f"{seg}.parquet", seg, SEG_TS[seg], _poses(seg))
    return root


def _det_box(row: dict) -> dict[str, float]:
    return {"center_x": row["x"], "center_y": row["y"], "center_z": row["z"], "length": row["length"],
            "width": row["width"], "height": row["height"], "heading": row["heading"]}


@pytest.fixture()
def detections_bin(tmp_path) -> Path:
    ta, tb = SEG_TS["segA"], SEG_TS["segB"]
    data = b"".join([
        fx.encode_object("segA", ta[0], _det_box(CAR), 1, 0.875,
                         metadata={"speed_x": 2.5, "speed_y": 0.25, "accel_x": 0.5, "accel_y": 0.0}),
        fx.encode_object("segA", ta[0], _det_box(PED), 2, 0.5),  # no metadata
        fx.encode_object("segB", tb[0], _det_box(CYC), 4, 0.25, metadata={"speed_x": 4.0}),
        fx.encode_object("segA", ta[3], _det_box(CAR), 1, 0.75, metadata={"speed_y": -1.0}),
        fx.encode_object("segA", ta[1], _det_box(PED), 2, 1.0),
    ])
    path = tmp_path / "dets.bin"
    path.write_bytes(data)
    return path


# ---------------------------------------------------------------------------------------------
# descriptors


def _parse_proto_text(text: str) -> tuple[set, set]:
    """(message, field, number, type, label) and (enum, value, number) from the .proto text."""
    text = re.sub(r"//[^\n]*", "", text)
    fields, values, stack = set(), set(), []
    for token in re.finditer(r"(message|enum)\s+(\w+)\s*\{|\}|(optional|repeated)\s+([\w.]+)\s+"
                             r"(\w+)\s*=\s*(\d+)\s*;|(\w+)\s*=\s*(\d+)\s*;", text):
        if token.group(1):
            stack.append((token.group(1), token.group(2)))
        elif token.group(0) == "}":
            stack.pop()
        elif token.group(3):
            scope = ".".join(n for _, n in stack)
            fields.add((scope, token.group(5), int(token.group(6)), token.group(4),
                        token.group(3)))
        elif stack and stack[-1][0] == "enum":
            values.add((".".join(n for _, n in stack), token.group(7), int(token.group(8))))
    return fields, values


def test_descriptors_match_the_proto_text():
    fields, values = _parse_proto_text(PROTO_TEXT.read_text())
    fdp = wproto.file_descriptor_proto()
    assert fdp.package == "waymo.open_dataset" and fdp.syntax == "proto2"
    scalar = {descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE: "double",
              descriptor_pb2.FieldDescriptorProto.TYPE_FLOAT: "float",
              descriptor_pb2.FieldDescriptorProto.TYPE_INT64: "int64",
              descriptor_pb2.FieldDescriptorProto.TYPE_STRING: "string"}
    label = {descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL: "optional",
             descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED: "repeated"}
    built = set()
    for msg, rows in wproto.MESSAGES.items():
        for name, number, ftype, flabel, type_name in rows:
            short = type_name.split(".")[-1] if type_name else scalar[ftype]
            built.add((msg, name, number, short, label[flabel]))
    assert built == fields
    assert {(e, n, v) for e, vals in wproto.ENUMS.items() for n, v in vals} == values
    # The numbers, spelled out: width (4) before length (5).
    assert ("Label.Box", "width", 4, "double", "optional") in fields
    assert ("Label.Box", "length", 5, "double", "optional") in fields
    assert wproto.Object.DESCRIPTOR.fields_by_name["frame_timestamp_micros"].number == 5


# ---------------------------------------------------------------------------------------------
# v1 Objects: wire format


def _tracks(rows: list[tuple]) -> BoxTable:
    ts, boxes, types, ids, scores, speed, accel = zip(*rows, strict=True)
    return BoxTable.from_columns(TableKind.TRACKS, list(ts), np.array(boxes), list(types),
                                 object_ids=list(ids), scores=np.array(scores),
                                 speed=np.array(speed), accel=np.array(accel))


BOX = [1.5, -2.25, 0.75, 4.5, 2.0, 1.6, 0.5]  # x, y, z, length, width, height, heading


def test_exported_bytes_equal_the_hand_encoded_wire_format():
    tracks = _tracks([(T0, BOX, 1, "7", 0.5, [3.0, -1.0], [0.25, 0.0])])
    expected = fx.encode_object(
        "segA", T0, {"center_x": 1.5, "center_y": -2.25, "center_z": 0.75, "width": 2.0,
                     "length": 4.5, "height": 1.6, "heading": 0.5}, 1, 0.5, object_id="7",
        metadata={"speed_x": 3.0, "speed_y": -1.0, "accel_x": 0.25, "accel_y": 0.0})
    assert encode_objects("segA", tracks) == expected


def test_exported_fields_decode_one_by_one(tmp_path):
    tracks = _tracks([
        (T0, BOX, 2, "ped-3", 0.25, [np.nan, 1.0], [np.nan, np.nan]),
        (T0 + 100_000, BOX, 4, "x", 1.0, [np.nan, np.nan], [np.nan, np.nan]),
    ])
    path = tmp_path / "out.bin"
    assert write_objects(path, {"seg": tracks}) == 2
    top = fx.decode_fields(path.read_bytes())
    assert [(f, w) for f, w, _ in top] == [(1, 2), (1, 2)]
    obj = fx.decode_fields(top[0][2])
    assert [(f, w) for f, w, _ in obj] == [(1, 2), (2, 5), (4, 2), (5, 0)]
    assert obj[1][2] == 0.25 and obj[2][2] == b"seg" and obj[3][2] == T0
    label = dict((f, v) for f, _, v in fx.decode_fields(obj[0][2]))
    assert label[3] == 2 and label[4] == b"ped-3"
    box = dict((f, v) for f, _, v in fx.decode_fields(label[1]))
    assert box == {1: 1.5, 2: -2.25, 3: 0.75, 4: 2.0, 5: 4.5, 6: 1.6, 7: 0.5}
    # Null speed_x and null accelerations are left unset: only speed_y (field 2) is written.
    assert fx.decode_fields(label[2]) == [(2, 1, 1.0)]
    # All motion null: no metadata at all.
    label2 = [f for f, _, _ in fx.decode_fields(fx.decode_fields(top[1][2])[0][2])]
    assert label2 == [1, 3, 4]


def test_reading_hand_encoded_detections_keeps_units_order_and_nulls(detections_bin):
    dets, rows = read_objects(detections_bin, return_rows=True)
    assert list(dets) == ["segA", "segB"]
    a = dets["segA"]
    np.testing.assert_array_equal(rows["segA"], [0, 1, 4, 3])  # sorted by time, file order within
    np.testing.assert_array_equal(a.timestamps_micros, [SEG_TS["segA"][i] for i in (0, 0, 1, 3)])
    np.testing.assert_allclose(a.boxes[0], [12.5, -3.25, 0.9, 4.6, 1.9, 1.55, 0.3])
    np.testing.assert_allclose(a.scores, [0.875, 0.5, 1.0, 0.75])
    np.testing.assert_array_equal(a.types, [1, 2, 2, 1])
    np.testing.assert_allclose(a.speed[0], [2.5, 0.25])
    np.testing.assert_allclose(a.accel[0], [0.5, 0.0])  # an explicit 0.0 is not null
    assert np.isnan(a.speed[1]).all() and np.isnan(a.accel[1]).all()
    assert np.isnan(a.speed[3, 0]) and a.speed[3, 1] == -1.0
    assert a.features.shape == (4, 0) and not a.feature_valid.any()
    b = dets["segB"]
    # heading 3.5 rad is wrapped into [-pi, pi)
    assert b.boxes[0, 6] == pytest.approx(3.5 - 2 * np.pi)
    assert b.speed[0, 0] == 4.0 and np.isnan(b.speed[0, 1])


# ---------------------------------------------------------------------------------------------
# import / export


def test_import_v2_labels_poses_and_empty_frames(wod_v2, tmp_path):
    summary = import_waymo(tmp_path / "ds", wod_v2=wod_v2)
    assert (summary.segments, summary.frames, summary.labels, summary.detections) == (2, 6, 6, 0)
    folder = DatasetFolder(tmp_path / "ds")
    assert folder.segment_names() == ["segA", "segB"]
    seg = folder.read_segment("segA")
    np.testing.assert_array_equal(seg.timestamps_micros, SEG_TS["segA"])
    np.testing.assert_allclose(seg.world_from_vehicle, _poses("segA"))
    lab = seg.labels
    frames = list(seg.frames())
    assert [len(f.labels) for f in frames] == [2, 2, 0, 1]  # frame 2: no boxes, still a frame
    assert all(len(f.detections) == 0 for f in frames)
    # size.x is the length (along the heading), size.y the width.
    np.testing.assert_allclose(lab.boxes[0], [12.5, -3.25, 0.9, 4.6, 1.9, 1.55, 0.3])
    np.testing.assert_allclose(lab.boxes[4, 0], 14.0)
    assert lab.object_ids.tolist() == ["car1", "ped1", "car1", "ped1", "car1"]
    np.testing.assert_array_equal(lab.num_lidar_points, [250, 4, 250, 4, 250])
    np.testing.assert_array_equal(lab.difficulty, [1, 2, 1, 2, 1])
    np.testing.assert_allclose(lab.speed[0], [3.0, 0.5])
    np.testing.assert_allclose(lab.accel[0], [0.25, -0.125])
    # Null speeds stay null on disk, not zero.
    table = pq.read_table(folder.path(TableKind.LABELS, "segA"))
    assert table.column("speed_x").to_pylist() == [3.0, None, 3.0, None, 3.0]
    assert table.schema == schema_for(TableKind.LABELS)
    segb = folder.read_segment("segB").labels
    assert segb.boxes[0, 6] == pytest.approx(3.5 - 2 * np.pi)
    assert segb.speed[0, 0] == 5.0 and np.isnan(segb.accel[0]).all()
    assert segb.difficulty[0] == 0


def test_import_detections_with_v2_poses(wod_v2, detections_bin, tmp_path):
    summary = import_waymo(tmp_path / "ds", wod_v2=wod_v2, detections=detections_bin)
    assert summary.detections == 5
    seg = DatasetFolder(tmp_path / "ds").read_segment("segA")
    assert [len(f.detections) for f in seg.frames()] == [2, 1, 0, 1]
    table = pq.read_table(DatasetFolder(tmp_path / "ds").path(TableKind.DETECTIONS, "segA"))
    assert table.column("features").null_count == 4
    assert table.column("speed_x").to_pylist() == [2.5, None, None, None]


def test_unlabelled_v2_folder_writes_no_labels(wod_v2, tmp_path):
    for p in (wod_v2 / "lidar_box").iterdir():
        p.unlink()
    (wod_v2 / "lidar_box").rmdir()
    summary = import_waymo(tmp_path / "ds", wod_v2=wod_v2)
    assert not summary.has_labels and not DatasetFolder(tmp_path / "ds").has_labels


def test_import_export_round_trip(wod_v2, detections_bin, tmp_path):
    import_waymo(tmp_path / "ds", wod_v2=wod_v2, detections=detections_bin)
    folder = DatasetFolder(tmp_path / "ds")
    tracks_dir = tmp_path / "tracks"
    for seg in folder.segments():
        lab = seg.labels
        tracks = BoxTable.from_columns(
            TableKind.TRACKS, lab.timestamps_micros, lab.boxes, lab.types,
            object_ids=lab.object_ids, scores=np.linspace(0.1, 0.9, len(lab)),
            speed=lab.speed, accel=lab.accel)
        write_table(tracks_dir / f"{seg.name}.parquet", TableKind.TRACKS, seg.name, tracks)
    out = tmp_path / "tracks.bin"
    assert export_waymo(tracks_dir, out) == 6
    back = read_objects(out)
    ref = read_tracks_folder(tracks_dir)
    assert list(back) == list(ref) == ["segA", "segB"]
    for name, table in ref.items():
        got = back[name]
        np.testing.assert_array_equal(got.timestamps_micros, table.timestamps_micros)
        np.testing.assert_array_equal(got.boxes, table.boxes)  # doubles: bit-exact
        np.testing.assert_array_equal(got.types, table.types)
        np.testing.assert_array_equal(got.scores, table.scores)  # float32 both ways
        np.testing.assert_array_equal(got.speed, table.speed)  # NaN where null
        np.testing.assert_array_equal(got.accel, table.accel)
    # object.id carries the track id: decode it from the bytes directly.
    first = fx.decode_fields(fx.decode_fields(out.read_bytes())[0][2])
    label = dict((f, v) for f, _, v in fx.decode_fields(first[0][2]))
    assert label[4] == b"car1"
    # The exported file imports again as detections of the same frames.
    summary = import_waymo(tmp_path / "ds2", wod_v2=wod_v2, detections=out)
    assert summary.detections == 6
    seg = DatasetFolder(tmp_path / "ds2").read_segment("segA")
    np.testing.assert_array_equal(seg.detections.boxes, ref["segA"].boxes)
    # Same tracks, same bytes.
    assert export_waymo(tracks_dir, tmp_path / "again.bin") == 6
    assert (tmp_path / "again.bin").read_bytes() == out.read_bytes()


def test_identity_poses_opt_in(detections_bin, tmp_path):
    with pytest.raises(InputError, match="need ego poses"):
        import_waymo(tmp_path / "ds", detections=detections_bin)
    with pytest.warns(IdentityPosesWarning):
        summary = import_waymo(tmp_path / "ds", detections=detections_bin, identity_poses=True)
    assert (summary.segments, summary.frames, summary.detections) == (2, 4, 5)
    seg = DatasetFolder(tmp_path / "ds").read_segment("segA")
    np.testing.assert_array_equal(seg.timestamps_micros, [SEG_TS["segA"][i] for i in (0, 1, 3)])
    np.testing.assert_array_equal(seg.world_from_vehicle, np.broadcast_to(np.eye(4), (3, 4, 4)))


# ---------------------------------------------------------------------------------------------
# errors: one line, naming the file


def _truncate(path: Path) -> Path:
    path.write_bytes(path.read_bytes()[:-7])
    return path


def _garbage(path: Path) -> Path:
    path.write_bytes(b"\x0a\x05abc" + b"\xff" * 3 + b"\x0f\x0f")
    return path


def _drop_column(root: Path) -> Path:
    path = root / "lidar_box" / "segB.parquet"
    pq.write_table(pq.read_table(path).drop_columns(["[LiDARBoxComponent].difficulty_level.tracking"]),
                   path)
    return path


def _bad_size(root: Path) -> Path:
    path = root / "lidar_box" / "segA.parquet"
    t = pq.read_table(path)
    col = "[LiDARBoxComponent].box.size.y"
    values = t.column(col).to_pylist()
    values[3] = 0.0
    pq.write_table(t.set_column(t.column_names.index(col), col, [values]), path)
    return path


def _off_frame(path: Path) -> Path:
    path.write_bytes(path.read_bytes() + fx.encode_object("segB", T0 + 5_050_000, _det_box(CYC), 4, 0.5))
    return path


def _unknown_context(path: Path) -> Path:
    path.write_bytes(path.read_bytes() + fx.encode_object("segZ", T0, _det_box(CYC), 4, 0.5))
    return path


def _bad_score(path: Path) -> Path:
    path.write_bytes(path.read_bytes() + fx.encode_object("segB", T0, _det_box(CYC), 4, 1.5))
    return path


def _negative_width(path: Path) -> Path:
    path.write_bytes(path.read_bytes() + fx.encode_object("segB", T0, {**_det_box(CYC), "width": -1.0},
                                                          4, 0.5))
    return path


@pytest.mark.parametrize(
    ("target", "damage", "message", "column", "row"),
    [
        pytest.param("bin", _truncate, "truncated: object 4", None, None, id="truncated bin"),
        pytest.param("bin", _garbage, "corrupt", None, None, id="corrupt bin"),
        pytest.param("wod", _drop_column, "missing column",
                     "[LiDARBoxComponent].difficulty_level.tracking", None, id="missing parquet column"),
        pytest.param("wod", _bad_size, "non-positive size", "[LiDARBoxComponent].box.size.y", 3,
                     id="zero width in lidar_box"),
        pytest.param("bin", _off_frame, "not a frame", "frame_timestamp_micros", 5,
                     id="detection between frames"),
        pytest.param("bin", _unknown_context, "no vehicle_pose", "context_name", 5,
                     id="segment without poses"),
        pytest.param("bin", _bad_score, r"outside \[0, 1\]", "score", 5, id="score above 1"),
        pytest.param("bin", _negative_width, "non-positive size", "object.box.width", 5,
                     id="negative width in bin"),
    ],
)
def test_bad_input_is_a_one_line_error_naming_the_file(wod_v2, detections_bin, tmp_path, capsys,
                                                      target, damage, message, column, row):
    bad = damage(detections_bin if target == "bin" else wod_v2)
    with pytest.raises(InputError, match=message) as info:
        import_waymo(tmp_path / "ds", wod_v2=wod_v2, detections=detections_bin)
    assert info.value.path == str(bad)
    assert (info.value.column, info.value.row) == (column, row)
    assert not (tmp_path / "ds").exists()  # nothing half-written
    with pytest.raises(SystemExit) as exit_info:
        main(["import-waymo", "--wod-v2", str(wod_v2), "--detections", str(detections_bin),
              "--out", str(tmp_path / "ds")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and err.startswith("sttrack: error: ")


def test_cli_import_export_and_refusals(wod_v2, detections_bin, tmp_path, capsys):
    assert main(["import-waymo", "--wod-v2", str(wod_v2), "--detections", str(detections_bin),
                 "--out", str(tmp_path / "ds")]) is None
    assert "2 segments, 6 frames, 6 labels, 5 detections" in capsys.readouterr().out
    # A non-empty output folder is refused.
    with pytest.raises(SystemExit) as info:
        main(["import-waymo", "--wod-v2", str(wod_v2), "--out", str(tmp_path / "ds")])
    assert info.value.code == 2 and "not an empty folder" in capsys.readouterr().err
    # Detections alone need --identity-poses, which warns in one line.
    with pytest.raises(SystemExit):
        main(["import-waymo", "--detections", str(detections_bin), "--out", str(tmp_path / "d2")])
    assert "--identity-poses" in capsys.readouterr().err
    main(["import-waymo", "--detections", str(detections_bin), "--identity-poses", "--out",
          str(tmp_path / "d2")])
    assert capsys.readouterr().err.startswith("sttrack: warning: no ego poses")
    # Export of a tracks folder written by hand.
    tracks = _tracks([(T0, BOX, 1, "1", 0.5, [1.0, 2.0], [0.0, 0.0])])
    write_table(tmp_path / "tr" / "s.parquet", TableKind.TRACKS, "s", tracks)
    main(["export-waymo", "--tracks", str(tmp_path / "tr"), "--out", str(tmp_path / "t.bin")])
    assert "1 objects" in capsys.readouterr().out
    assert read_objects(tmp_path / "t.bin")["s"].speed.tolist() == [[1.0, 2.0]]
    with pytest.raises(SystemExit):
        main(["export-waymo", "--tracks", str(tmp_path / "nope"), "--out", str(tmp_path / "x.bin")])
    assert "tracks folder not found" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["import-waymo", "export-waymo"])
def test_help(command, capsys):
    main([command, "--help"])
    out = capsys.readouterr().out
    assert out.startswith(f"Usage: sttrack {command}") and "--out" in out


def test_score_is_float32_on_the_wire():
    tracks = _tracks([(T0, BOX, 1, "a", 0.1, [0.0, 0.0], [0.0, 0.0])])
    obj = fx.decode_fields(fx.decode_fields(encode_objects("s", tracks))[0][2])
    assert obj[1][:2] == (2, 5)
    assert obj[1][2] == struct.unpack("<f", struct.pack("<f", 0.1))[0]


# ---------------------------------------------------------------------------------------------
# the compiled decoder agrees with protobuf


def _random_objects(rng: np.random.Generator, n: int) -> bytes:
    """Objects with random presence of every field, interleaved segments and unknown fields."""
    parts = []
    for _ in range(n):
        obj = wproto.Object()
        if rng.random() < 0.95:
            obj.context_name = str(rng.choice(["segA", "segB", "ségC"]))
        if rng.random() < 0.95:
            obj.frame_timestamp_micros = int(rng.integers(-5, 2**62))
        if rng.random() < 0.95:
            obj.score = float(rng.random())
        label = obj.object
        if rng.random() < 0.95:
            for f in ("center_x", "center_y", "center_z", "width", "length", "height", "heading"):
                if rng.random() < 0.9:
                    setattr(label.box, f, float(rng.normal(0, 10)))
        if rng.random() < 0.7:
            for f in ("speed_x", "speed_y", "accel_x", "accel_y"):
                if rng.random() < 0.6:
                    setattr(label.metadata, f, float(rng.normal()))
        if rng.random() < 0.9:
            label.type = int(rng.integers(0, 5))
        if rng.random() < 0.5:
            label.id = "id-" + str(rng.integers(100))
        data = obj.SerializeToString()
        if rng.random() < 0.3:  # unknown fields: Object.camera_name (6), Box.speed_z-like (8)
            data += fx.f_varint(6, 3) + fx.f_bytes(1, fx.f_double(8, 1.5) + fx.f_double(4, 2.5))
        if rng.random() < 0.2:  # a repeated scalar: the last value wins
            data += fx.f_float(2, 0.125)
        parts.append(fx.f_bytes(1, data))
    return b"".join(parts)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_decoder_matches_protobuf(seed, tmp_path):
    from sttrack.data.waymo import v1, wire

    data = _random_objects(np.random.default_rng(seed), 60)
    fast = wire.decode_objects(data)
    assert fast is not None
    ref = v1.decode_columns(data, tmp_path / "x.bin", fast=False)
    assert fast.keys() == ref.keys()
    for key in fast:
        np.testing.assert_array_equal(fast[key], ref[key], err_msg=key)
    assert (fast["present"] != wire.HAS_CONTEXT | wire.HAS_TS | wire.HAS_SCORE | wire.HAS_BOX).any()


@pytest.mark.parametrize(
    "data",
    [
        pytest.param(fx.f_bytes(1, fx.f_varint(2, 7)), id="score with a varint wire type"),
        pytest.param(fx.f_bytes(1, fx.f_bytes(1, fx.f_bytes(1, fx.f_float(4, 1.0)))),
                     id="box width as a float"),
        pytest.param(fx.encode_object("s", 1, {"width": 1.0}, 1, 0.5)[:-1], id="truncated"),
        pytest.param(b"\x0b\x0c", id="group wire type"),
    ],
)
def test_compiled_decoder_defers_to_protobuf_on_odd_encodings(data, tmp_path):
    from sttrack.data.waymo import v1, wire

    assert wire.decode_objects(data) is None
    path = tmp_path / "odd.bin"
    path.write_bytes(data)
    try:
        ref = v1.decode_columns(data, path, fast=False)
    except InputError as exc:
        with pytest.raises(InputError) as info:
            read_objects(path)
        assert str(info.value) == str(exc)
    else:
        got = v1.decode_columns(data, path)
        for key in ref:
            np.testing.assert_array_equal(got[key], ref[key])


def test_fast_and_protobuf_readers_give_the_same_tables(detections_bin):
    fast = read_objects(detections_bin)
    slow = read_objects(detections_bin, fast=False)
    for name in fast:
        for attr in ("timestamps_micros", "boxes", "types", "scores", "speed", "accel"):
            np.testing.assert_array_equal(getattr(fast[name], attr), getattr(slow[name], attr))


def test_enum_value_outside_the_waymo_enum_is_reported(tmp_path):
    path = tmp_path / "t.bin"
    path.write_bytes(fx.encode_object("s", 1, _det_box(CAR), 9, 0.5))
    with pytest.raises(InputError, match="unknown object type 9") as info:
        read_objects(path)
    assert (info.value.column, info.value.row) == ("object.type", 0)


def test_outputs_are_as_readable_as_ordinary_files(wod_v2, detections_bin, tmp_path):
    from sttrack.data.io import umask_mode

    import_waymo(tmp_path / "ds", wod_v2=wod_v2, detections=detections_bin)
    assert (tmp_path / "ds").stat().st_mode & 0o777 == umask_mode(directory=True)
    assert (tmp_path / "ds" / "labels" / "segA.parquet").stat().st_mode & 0o777 == umask_mode()
    write_objects(tmp_path / "t.bin", {"s": _tracks([(T0, BOX, 1, "a", 0.5, [0, 0], [0, 0])])})
    assert (tmp_path / "t.bin").stat().st_mode & 0o777 == umask_mode()


def test_segments_spread_over_files_and_files_with_several_segments(wod_v2, tmp_path):
    ta, tb = SEG_TS["segA"], SEG_TS["segB"]
    import pyarrow as pa

    # One lidar_box file holding segB and a late part of segA; segA's first file loses that part.
    first = pq.read_table(wod_v2 / "lidar_box" / "segA.parquet")
    pq.write_table(first.slice(0, 4), wod_v2 / "lidar_box" / "segA.parquet")
    other = pq.read_table(wod_v2 / "lidar_box" / "segB.parquet")
    pq.write_table(pa.concat_tables([other, first.slice(4)]), wod_v2 / "lidar_box" / "mixed.parquet")
    (wod_v2 / "lidar_box" / "segB.parquet").unlink()
    # Poses of both segments in one file, segA's rows in reverse time order.
    poses = pa.concat_tables([pq.read_table(wod_v2 / "vehicle_pose" / f"{s}.parquet") for s in SEG_TS])
    for s in SEG_TS:
        (wod_v2 / "vehicle_pose" / f"{s}.parquet").unlink()
    pq.write_table(poses.take(pa.array([3, 2, 1, 0, 4, 5])), wod_v2 / "vehicle_pose" / "all.parquet")
    summary = import_waymo(tmp_path / "ds", wod_v2=wod_v2)
    assert (summary.segments, summary.frames, summary.labels) == (2, 6, 6)
    seg = DatasetFolder(tmp_path / "ds").read_segment("segA")
    np.testing.assert_array_equal(seg.timestamps_micros, ta)
    np.testing.assert_allclose(seg.world_from_vehicle, _poses("segA"))
    assert [len(f.labels) for f in seg.frames()] == [2, 2, 0, 1]
    assert DatasetFolder(tmp_path / "ds").read_segment("segB").labels.timestamps_micros.tolist() == [tb[1]]


def test_import_is_deterministic(wod_v2, detections_bin, tmp_path):
    for out in ("a", "b"):
        import_waymo(tmp_path / out, wod_v2=wod_v2, detections=detections_bin)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*.parquet"))
    assert len(files) == 6
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel


def test_duplicate_pose_frame_and_duplicate_box_id(wod_v2, tmp_path):
    path = wod_v2 / "lidar_box" / "segA.parquet"
    t = pq.read_table(path)
    ids = t.column("key.laser_object_id").to_pylist()
    ids[1] = "car1"  # frame 0's pedestrian gets the vehicle's id: another object, no error
    t = t.set_column(t.column_names.index("key.laser_object_id"), "key.laser_object_id", [ids])
    pq.write_table(t, path)
    import_waymo(tmp_path / "ok", wod_v2=wod_v2)
    types = t.column("[LiDARBoxComponent].type").to_pylist()
    types[1] = types[0]  # two vehicles with id car1 in frame 0
    pq.write_table(t.set_column(t.column_names.index("[LiDARBoxComponent].type"),
                                "[LiDARBoxComponent].type", [types]), path)
    with pytest.raises(InputError, match="duplicate object id 'car1' within type 1") as info:
        import_waymo(tmp_path / "ds", wod_v2=wod_v2)
    assert (info.value.path, info.value.column, info.value.row) == (str(path), "key.laser_object_id", 1)
    pose = wod_v2 / "vehicle_pose" / "segB.parquet"
    t = pq.read_table(pose)
    pq.write_table(t.take([0, 1, 1]), pose)
    with pytest.raises(InputError, match="duplicate pose") as info:
        import_waymo(tmp_path / "ds", wod_v2=wod_v2)
    assert (info.value.path, info.value.row) == (str(pose), 2)


@pytest.mark.slow
def test_cli_flow_import_track_eval_export(wod_v2, detections_bin, tmp_path, capsys):
    import json

    ds, tr, out = tmp_path / "ds", tmp_path / "tracks", tmp_path / "kf.bin"
    main(["import-waymo", "--wod-v2", str(wod_v2), "--detections", str(detections_bin), "--out", str(ds)])
    main(["track", "--data", str(ds), "--tracker", "kf", "--out", str(tr)])
    main(["eval", "--data", str(ds), "--tracks", str(tr), "--json", str(tmp_path / "kf.json")])
    assert "vehicle" in json.loads((tmp_path / "kf.json").read_text())["classes"]
    main(["export-waymo", "--tracks", str(tr), "--out", str(out)])
    back, ref = read_objects(out), read_tracks_folder(tr)
    assert sum(len(t) for t in back.values()) == sum(len(t) for t in ref.values()) > 0
    for name, table in back.items():
        np.testing.assert_array_equal(table.boxes, ref[name].boxes)
