"""Waymo v1 ``Objects`` binaries (prediction files, tracking submissions) in and out.

An ``Objects`` file is one serialized ``waymo.open_dataset.Objects`` message (``wod_v1.proto``):
a repeated ``Object`` holding a ``Label`` (box, metadata, type, id), a score, the segment's
``context_name`` and the frame's ``frame_timestamp_micros``. Conventions are those of our tables
(DESIGN §3): vehicle frame, metres, radians; the only trap is that ``Label.Box`` numbers ``width``
(field 4) before ``length`` (field 5), and our ``(N, 7)`` boxes hold length before width.

Fields are optional (proto2): a ``Metadata`` speed or acceleration component that is not set
reads as null (NaN), and a null one in our tables is not written.

Parsing goes through the ``protobuf`` package; the per-object field access is a Python loop
(about 1 µs per field on this machine, a few seconds per million objects), which protobuf's API
does not let us vectorise.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from operator import attrgetter, methodcaller
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import DecodeError

from sttrack.data.io import BoxTable, atomic_open
from sttrack.data.schema import TableKind
from sttrack.data.waymo import proto, wire
from sttrack.errors import InputError
from sttrack.geometry.transforms import wrap_angle
from sttrack.types import ObjectType

_VALID_TYPES = np.array([t.value for t in ObjectType])
# Our box column order, as Label.Box field names.
_BOX_FIELDS = ("center_x", "center_y", "center_z", "length", "width", "height", "heading")
_MOTION_FIELDS = ("speed_x", "speed_y", "accel_x", "accel_y")


def _read_varint(data: bytes, pos: int) -> tuple[int, int]:
    """Decodes a base-128 varint at ``pos``; returns (value, next position)."""
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 63:
            raise IndexError
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


def _locate_corruption(data: bytes) -> str:
    """Explains where a file that protobuf could not parse goes wrong (top-level scan)."""
    pos = index = 0
    while pos < len(data):
        start = pos
        try:
            tag, pos = _read_varint(data, pos)
            field, wire = tag >> 3, tag & 7
            if wire == 2:
                size, pos = _read_varint(data, pos)
                if pos + size > len(data):
                    return (f"truncated: object {index} at byte {start} needs {size} bytes, only "
                            f"{len(data) - pos} left (the file is cut off)")
                if field == 1:
                    try:
                        proto.Object.FromString(data[pos:pos + size])
                    except DecodeError:
                        return f"corrupt: object {index} at byte {start} is not a valid Object"
                    index += 1
                pos += size
            elif wire == 0:
                _, pos = _read_varint(data, pos)
            elif wire in (1, 5):
                pos += 8 if wire == 1 else 4
            else:
                return f"corrupt at byte {start}: invalid wire type {wire} (not an Objects file?)"
        except IndexError:
            return f"truncated at byte {start} (the file is cut off)"
    if pos > len(data):
        return "truncated (the file is cut off)"
    return "not a valid Waymo v1 Objects protobuf"


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a Waymo v1 Objects .bin file", path=path) from None


def _columns_protobuf(data: bytes, path: Path) -> dict[str, np.ndarray]:
    """The columns of :func:`wire.decode_objects`, through the protobuf package (reference)."""
    try:
        message = proto.Objects.FromString(data)
    except DecodeError:
        raise InputError(_locate_corruption(data), path=path) from None
    objects = list(message.objects)
    n = len(objects)
    # attrgetter / methodcaller make each per-object access one C call.
    labels = list(map(attrgetter("object"), objects))
    present = np.zeros(n, np.int64)
    for bit, holder, name in ((wire.HAS_CONTEXT, objects, "context_name"),
                              (wire.HAS_TS, objects, "frame_timestamp_micros"),
                              (wire.HAS_SCORE, objects, "score"), (wire.HAS_BOX, labels, "box")):
        present |= bit * np.fromiter(map(methodcaller("HasField", name), holder), bool, n)
    motion = np.full((n, 4), np.nan)
    has_meta = np.fromiter(map(methodcaller("HasField", "metadata"), labels), bool, n)
    column_of = {proto.Metadata.DESCRIPTOR.fields_by_name[f].number: j
                 for j, f in enumerate(_MOTION_FIELDS)}
    for i in np.flatnonzero(has_meta).tolist():  # ListFields lists only the fields that are set
        for fd, value in labels[i].metadata.ListFields():
            if fd.number in column_of:
                motion[i, column_of[fd.number]] = value
    contexts = np.empty(n, dtype=object)
    contexts[:] = list(map(attrgetter("context_name"), objects))
    return {
        "context_name": contexts,
        "frame_timestamp_micros": np.fromiter(map(attrgetter("frame_timestamp_micros"), objects),
                                              np.int64, n),
        "score": np.fromiter(map(attrgetter("score"), objects), np.float32, n),
        "type": np.fromiter(map(attrgetter("type"), labels), np.int64, n),
        "boxes": np.array(list(map(attrgetter(*(f"box.{f}" for f in _BOX_FIELDS)), labels)),
                          dtype=np.float64).reshape(n, 7),
        "motion": motion,
        "present": present,
    }


def decode_columns(data: bytes, path: Path, fast: bool = True) -> dict[str, np.ndarray]:
    """Decodes ``Objects`` bytes into columns: the compiled decoder, else protobuf.

    Args:
        data: the file's bytes.
        path: the file, for error messages.
        fast: try :func:`wire.decode_objects` first (False: protobuf only, the reference).
    """
    columns = wire.decode_objects(data) if fast else None
    if columns is None:
        columns = _columns_protobuf(data, path)
    if data and not len(columns["type"]):
        raise InputError("holds no Object (not a Waymo v1 Objects file?)", path=path)
    return columns


def _bad(mask: np.ndarray) -> int | None:
    return int(np.flatnonzero(mask)[0]) if mask.any() else None


def read_objects(path: str | Path, return_rows: bool = False, fast: bool = True) -> Any:
    """Reads a v1 ``Objects`` binary as detections tables, one per ``context_name``.

    Args:
        path: the ``.bin`` file.
        return_rows: also return, per segment, the (R,) index in the file of each table row.
        fast: decode with the compiled decoder where it can (False: protobuf only; the
            results are the same, tests check it).

    Returns:
        Detections per segment name (sorted by name), rows sorted by timestamp, file order kept
        within a frame; no appearance features; speed/acceleration from ``Label.metadata`` where
        set, else NaN (null). With ``return_rows``, the pair (detections, row indices).

    Raises:
        InputError: an unreadable, truncated or corrupt file, or an object with an empty
            ``context_name``, no box, a non-finite or non-positive box value, an unknown type or
            a score outside [0, 1]; names the file, the field and the object's index.
    """
    path = Path(path)
    cols = decode_columns(_read_bytes(path), path, fast=fast)
    contexts, ts, scores = cols["context_name"], cols["frame_timestamp_micros"], cols["score"]
    types, boxes, motion, present = cols["type"], cols["boxes"], cols["motion"], cols["present"]
    for bit, name in ((wire.HAS_CONTEXT, "context_name"), (wire.HAS_TS, "frame_timestamp_micros"),
                      (wire.HAS_SCORE, "score"), (wire.HAS_BOX, "object.box")):
        if (r := _bad((present & bit) == 0)) is not None:
            raise InputError("not set", path=path, column=name, row=r)

    if (r := _bad(contexts == "")) is not None:
        raise InputError("empty context_name", path=path, column="context_name", row=r)
    names = sorted(set(contexts.tolist()))
    code_of = {name: k for k, name in enumerate(names)}
    codes = np.fromiter(map(code_of.__getitem__, contexts), np.int64, len(contexts))
    for k, name in enumerate(names):
        if "/" in name or "\\" in name or name.startswith("."):
            raise InputError(f"context_name {name!r} cannot be a segment file name", path=path,
                             column="context_name", row=_bad(codes == k))
    for j, f in enumerate(_BOX_FIELDS):
        if (r := _bad(~np.isfinite(boxes[:, j]))) is not None:
            raise InputError(f"non-finite value {boxes[r, j]}", path=path,
                             column=f"object.box.{f}", row=r)
        if 3 <= j <= 5 and (r := _bad(boxes[:, j] <= 0)) is not None:
            raise InputError(f"non-positive size {boxes[r, j]}", path=path,
                             column=f"object.box.{f}", row=r)
    for j, f in enumerate(_MOTION_FIELDS):
        if (r := _bad(np.isinf(motion[:, j]))) is not None:
            raise InputError(f"infinite value {motion[r, j]}", path=path,
                             column=f"object.metadata.{f}", row=r)
    if (r := _bad(~np.isin(types, _VALID_TYPES))) is not None:
        raise InputError(f"unknown object type {types[r]} (Waymo enum: 0 unknown, 1 vehicle, "
                         "2 pedestrian, 3 sign, 4 cyclist)", path=path, column="object.type", row=r)
    if (r := _bad(~((scores >= 0) & (scores <= 1)))) is not None:
        raise InputError(f"score {scores[r]} outside [0, 1]", path=path, column="score", row=r)
    boxes[:, 6] = wrap_angle(boxes[:, 6])

    out: dict[str, BoxTable] = {}
    object_rows: dict[str, np.ndarray] = {}
    order = np.lexsort((ts, codes))  # stable: file order kept within a frame
    bounds = np.searchsorted(codes[order], np.arange(len(names) + 1))
    for k, name in enumerate(names):
        rows = order[bounds[k]:bounds[k + 1]]
        out[name] = BoxTable.from_columns(
            TableKind.DETECTIONS, ts[rows], boxes[rows], types[rows],
            speed=motion[rows, :2], accel=motion[rows, 2:], scores=scores[rows],
        )
        object_rows[name] = rows
    if return_rows:
        return out, object_rows
    return out


def encode_objects(segment: str, tracks: BoxTable) -> bytes:
    """Serializes one segment's tracks as ``Objects`` bytes (deterministic).

    Args:
        segment: the ``context_name``.
        tracks: rows of a tracks table (or a detections table: ids are then empty).

    Returns:
        The bytes; concatenating the bytes of several segments is again a valid ``Objects``
        message (a repeated field's entries may be split across concatenated messages).
    """
    message = proto.Objects()
    n = len(tracks)
    ids = [""] * n if tracks.object_ids is None else [str(i) for i in tracks.object_ids]
    scores = (np.ones(n, np.float32) if tracks.scores is None else tracks.scores).tolist()
    boxes = tracks.boxes.tolist()
    motion = np.concatenate([tracks.speed, tracks.accel], axis=1)
    finite = np.isfinite(motion)
    motion_rows = motion.tolist()
    finite_rows = finite.tolist()
    any_motion = finite.any(axis=1).tolist()
    types = tracks.types.tolist()
    ts = tracks.timestamps_micros.tolist()
    for i in range(n):
        obj = message.objects.add()
        label = obj.object
        box = label.box
        x, y, z, length, width, height, heading = boxes[i]
        box.center_x, box.center_y, box.center_z = x, y, z
        box.width, box.length, box.height, box.heading = width, length, height, heading
        if any_motion[i]:
            meta = label.metadata
            for f, value, ok in zip(_MOTION_FIELDS, motion_rows[i], finite_rows[i], strict=True):
                if ok:
                    setattr(meta, f, value)
        label.type = types[i]
        label.id = ids[i]
        obj.score = scores[i]
        obj.context_name = segment
        obj.frame_timestamp_micros = ts[i]
    return bytes(message.SerializeToString(deterministic=True))


def write_objects(path: str | Path, tables: Mapping[str, BoxTable] | Iterable[tuple[str, BoxTable]],
                  ) -> int:
    """Writes tracks of several segments as one ``Objects`` binary, atomically.

    Segments are written in the iteration order of ``tables`` (a mapping: sorted by name), rows
    in table order, so the same tracks give the same bytes.

    Args:
        path: the ``.bin`` file to write (replaced if it exists).
        tables: tracks per segment name.

    Returns:
        The number of objects written.
    """
    path = Path(path)
    items = sorted(tables.items()) if isinstance(tables, Mapping) else list(tables)
    count = 0
    with atomic_open(path, "wb") as f:
        for segment, table in items:
            f.write(encode_objects(segment, table))
            count += len(table)
    return count
