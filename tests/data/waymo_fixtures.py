"""Fixture writers for WOD files, independent of the code under test.

v1 ``Objects`` bytes are encoded by hand from the protobuf wire format (so a field-number mistake
in our descriptors cannot hide behind a symmetric reader/writer), and v2 components are written
with the exact v2 column names spelled out here, not imported from the reader.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

# ---------------------------------------------------------------------------------------------
# protobuf wire format


def varint(value: int) -> bytes:
    if value < 0:
        value += 1 << 64  # int64 negatives are 10-byte two's complement varints
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def tag(field: int, wire: int) -> bytes:
    return varint(field << 3 | wire)


def f_double(field: int, value: float) -> bytes:
    return tag(field, 1) + struct.pack("<d", value)


def f_float(field: int, value: float) -> bytes:
    return tag(field, 5) + struct.pack("<f", value)


def f_varint(field: int, value: int) -> bytes:
    return tag(field, 0) + varint(value)


def f_bytes(field: int, payload: bytes) -> bytes:
    return tag(field, 2) + varint(len(payload)) + payload


def encode_object(context: str, ts: int, box: dict[str, float], type_: int, score: float,
                  object_id: str | None = None, metadata: dict[str, float] | None = None) -> bytes:
    """One ``Objects.objects`` entry (field 1 of Objects), by the field numbers of the issue."""
    box_numbers = {"center_x": 1, "center_y": 2, "center_z": 3, "width": 4, "length": 5,
                   "height": 6, "heading": 7}
    meta_numbers = {"speed_x": 1, "speed_y": 2, "accel_x": 3, "accel_y": 4}
    box_bytes = b"".join(f_double(box_numbers[k], box[k]) for k in box_numbers if k in box)
    label = f_bytes(1, box_bytes)
    if metadata is not None:
        label += f_bytes(2, b"".join(f_double(meta_numbers[k], metadata[k])
                                     for k in meta_numbers if k in metadata))
    label += f_varint(3, type_)
    if object_id is not None:
        label += f_bytes(4, object_id.encode())
    obj = f_bytes(1, label) + f_float(2, score) + f_bytes(4, context.encode()) + f_varint(5, ts)
    return f_bytes(1, obj)


def decode_fields(data: bytes) -> list[tuple[int, int, object]]:
    """Decodes one message level into (field number, wire type, raw value) in byte order."""
    out = []
    pos = 0

    def read_varint() -> int:
        nonlocal pos
        value = shift = 0
        while True:
            b = data[pos]
            pos += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value

    while pos < len(data):
        key = read_varint()
        field, wire = key >> 3, key & 7
        if wire == 0:
            value: object = read_varint()
        elif wire == 1:
            value = struct.unpack("<d", data[pos:pos + 8])[0]
            pos += 8
        elif wire == 5:
            value = struct.unpack("<f", data[pos:pos + 4])[0]
            pos += 4
        elif wire == 2:
            size = read_varint()
            value = data[pos:pos + size]
            pos += size
        else:
            raise AssertionError(f"wire type {wire}")
        out.append((field, wire, value))
    return out


# ---------------------------------------------------------------------------------------------
# WOD v2 components

SEG = "key.segment_context_name"
TS = "key.frame_timestamp_micros"
OID = "key.laser_object_id"
B = "[LiDARBoxComponent]."
POSE = "[VehiclePoseComponent].world_from_vehicle.transform"


def write_lidar_box(path: Path, segment: str, rows: list[dict]) -> None:
    """Writes a lidar_box component file; each row dict uses short keys (see below)."""
    n = len(rows)

    def col(key, typ, default=None):
        return pa.array([r.get(key, default) for r in rows], typ)

    table = pa.table({
        SEG: pa.array([segment] * n, pa.string()),
        TS: col("ts", pa.int64()),
        OID: col("id", pa.string()),
        B + "box.center.x": col("x", pa.float64()),
        B + "box.center.y": col("y", pa.float64()),
        B + "box.center.z": col("z", pa.float64()),
        B + "box.size.x": col("length", pa.float64()),
        B + "box.size.y": col("width", pa.float64()),
        B + "box.size.z": col("height", pa.float64()),
        B + "box.heading": col("heading", pa.float64()),
        B + "type": col("type", pa.int8()),
        B + "num_lidar_points_in_box": col("points", pa.int64()),
        B + "num_top_lidar_points_in_box": col("points", pa.int64()),
        B + "speed.x": col("vx", pa.float64()),
        B + "speed.y": col("vy", pa.float64()),
        B + "speed.z": col("vz", pa.float64()),
        B + "acceleration.x": col("ax", pa.float64()),
        B + "acceleration.y": col("ay", pa.float64()),
        B + "acceleration.z": col("az", pa.float64()),
        B + "difficulty_level.detection": col("difficulty", pa.int8()),
        B + "difficulty_level.tracking": col("difficulty", pa.int8()),
    })
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def write_vehicle_pose(path: Path, segment: str, ts: list[int], poses: np.ndarray) -> None:
    """Writes a vehicle_pose component file (variable-size list column, as in WOD v2)."""
    table = pa.table({
        SEG: pa.array([segment] * len(ts), pa.string()),
        TS: pa.array(ts, pa.int64()),
        POSE: pa.array([p.reshape(-1).tolist() for p in poses], pa.list_(pa.float64())),
    })
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
