"""A fast decoder of v1 ``Objects`` bytes into columns (numba), checked against protobuf.

protobuf's Python API costs about 1 µs per sub-message and field access, so reading a WOD
prediction file of millions of objects through it takes minutes; the wire format of the few
fields we read is simple enough to decode in one compiled pass over the bytes (protobuf encoding
spec: varint keys ``field << 3 | wire_type``; wire types 0 varint, 1 64-bit, 2 length-delimited,
5 32-bit). The field numbers come from :mod:`sttrack.data.waymo.proto`'s table, not from this
file, so the two cannot drift apart.

Semantics follow protobuf's: unknown fields are skipped; a scalar that occurs twice keeps the
last value; a sub-message that occurs twice is merged (its fields, last wins). Anything this
decoder does not handle exactly like protobuf (a known field with an unexpected wire type, a
group, a malformed or truncated encoding) makes it give up and return ``None``; the caller then
parses with protobuf, which is the reference and produces the error messages.
"""

from __future__ import annotations

import numba
import numpy as np

from sttrack.data.waymo import proto

_N = {name: {f[0]: f[1] for f in fields} for name, fields in proto.MESSAGES.items()}
OBJECTS_OBJECTS = _N["Objects"]["objects"]
OBJ_LABEL, OBJ_SCORE = _N["Object"]["object"], _N["Object"]["score"]
OBJ_CONTEXT, OBJ_TS = _N["Object"]["context_name"], _N["Object"]["frame_timestamp_micros"]
LABEL_BOX, LABEL_META = _N["Label"]["box"], _N["Label"]["metadata"]
LABEL_TYPE, LABEL_ID = _N["Label"]["type"], _N["Label"]["id"]
# Column of each Label.Box field number in our (N, 7) box order (length before width).
BOX_COLUMN = np.full(16, -1, np.int64)
for _j, _f in enumerate(("center_x", "center_y", "center_z", "length", "width", "height", "heading")):
    BOX_COLUMN[_N["Label.Box"][_f]] = _j
META_COLUMN = np.full(16, -1, np.int64)
for _j, _f in enumerate(("speed_x", "speed_y", "accel_x", "accel_y")):
    META_COLUMN[_N["Label.Metadata"][_f]] = _j

# Presence bits of an object's fields.
HAS_CONTEXT, HAS_TS, HAS_SCORE, HAS_BOX = 1, 2, 4, 8

_FAIL = -1


@numba.njit(cache=True)
def _varint(buf, pos, end):  # type: ignore[no-untyped-def]
    """(value as uint64, next pos); next pos = -1 if malformed or past ``end``."""
    value = np.uint64(0)
    shift = 0
    while pos < end and shift < 64:
        b = buf[pos]
        pos += 1
        value |= np.uint64(b & 0x7F) << np.uint64(shift)
        if b < 0x80:
            return value, pos
        shift += 7
    return value, _FAIL


@numba.njit(cache=True)
def _skip(buf, pos, end, wire):  # type: ignore[no-untyped-def]
    """Skips one field's value; -1 if it cannot (groups, truncation)."""
    if wire == 0:
        _, pos = _varint(buf, pos, end)
        return pos
    if wire == 1:
        return pos + 8 if pos + 8 <= end else _FAIL
    if wire == 5:
        return pos + 4 if pos + 4 <= end else _FAIL
    if wire == 2:
        size, pos = _varint(buf, pos, end)
        if pos < 0 or size > np.uint64(end - pos):
            return _FAIL
        return pos + np.int64(size)
    return _FAIL


@numba.njit(cache=True)
def _count(buf):  # type: ignore[no-untyped-def]
    """Number of top-level ``objects`` entries; -1 if the top level is malformed."""
    pos, end, n = 0, len(buf), 0
    while pos < end:
        key, pos = _varint(buf, pos, end)
        if pos < 0:
            return _FAIL
        field, wire = np.int64(key >> np.uint64(3)), np.int64(key & np.uint64(7))
        if field == OBJECTS_OBJECTS and wire == 2:
            n += 1
        pos = _skip(buf, pos, end, wire)
        if pos < 0:
            return _FAIL
    return n


@numba.njit(cache=True)
def _doubles(buf, pos, end, columns, out, i):  # type: ignore[no-untyped-def]
    """Decodes a message of double fields (Box or Metadata) into ``out[i, columns[field]]``."""
    while pos < end:
        key, pos = _varint(buf, pos, end)
        if pos < 0:
            return False
        field, wire = np.int64(key >> np.uint64(3)), np.int64(key & np.uint64(7))
        col = columns[field] if 0 <= field < len(columns) else -1
        if col >= 0:
            if wire != 1 or pos + 8 > end:
                return False
            out[i, col] = buf[pos:pos + 8].view(np.float64)[0]
            pos += 8
        else:
            pos = _skip(buf, pos, end, wire)
            if pos < 0:
                return False
    return True


@numba.njit(cache=True)
def _label(buf, pos, end, i, boxes, motion, types, flags):  # type: ignore[no-untyped-def]
    while pos < end:
        key, pos = _varint(buf, pos, end)
        if pos < 0:
            return False
        field, wire = np.int64(key >> np.uint64(3)), np.int64(key & np.uint64(7))
        if field == LABEL_BOX or field == LABEL_META:  # noqa: SIM109 (numba: no tuple `in`)
            if wire != 2:
                return False
            size, pos = _varint(buf, pos, end)
            if pos < 0 or size > np.uint64(end - pos):
                return False
            stop = pos + np.int64(size)
            if field == LABEL_BOX:
                flags[i] |= HAS_BOX
                if not _doubles(buf, pos, stop, BOX_COLUMN, boxes, i):
                    return False
            elif not _doubles(buf, pos, stop, META_COLUMN, motion, i):
                return False
            pos = stop
        elif field == LABEL_TYPE:
            if wire != 0:
                return False
            value, pos = _varint(buf, pos, end)
            if pos < 0:
                return False
            # Raw enum value (int32; negatives are 10-byte varints). Unlike protobuf, which keeps
            # a value outside a proto2 enum as an unknown field, we keep it so that the reader
            # can report it.
            types[i] = np.int64(value)
        else:
            pos = _skip(buf, pos, end, wire)
            if pos < 0:
                return False
    return True


@numba.njit(cache=True)
def _decode(buf, n, ts, scores, types, boxes, motion, ctx_off, ctx_len, flags):  # type: ignore[no-untyped-def]
    pos, end, i = 0, len(buf), 0
    while pos < end:  # the top level was validated by _count
        key, pos = _varint(buf, pos, end)
        field, wire = np.int64(key >> np.uint64(3)), np.int64(key & np.uint64(7))
        if not (field == OBJECTS_OBJECTS and wire == 2):
            pos = _skip(buf, pos, end, wire)
            if pos < 0:
                return False
            continue
        size, pos = _varint(buf, pos, end)
        if pos < 0 or size > np.uint64(end - pos):
            return False
        stop = pos + np.int64(size)
        while pos < stop:
            k, pos = _varint(buf, pos, stop)
            if pos < 0:
                return False
            f, w = np.int64(k >> np.uint64(3)), np.int64(k & np.uint64(7))
            if f == OBJ_LABEL:
                if w != 2:
                    return False
                s, pos = _varint(buf, pos, stop)
                if pos < 0 or s > np.uint64(stop - pos):
                    return False
                if not _label(buf, pos, pos + np.int64(s), i, boxes, motion, types, flags):
                    return False
                pos += np.int64(s)
            elif f == OBJ_SCORE:
                if w != 5 or pos + 4 > stop:
                    return False
                scores[i] = buf[pos:pos + 4].view(np.float32)[0]
                flags[i] |= HAS_SCORE
                pos += 4
            elif f == OBJ_CONTEXT:
                if w != 2:
                    return False
                s, pos = _varint(buf, pos, stop)
                if pos < 0 or s > np.uint64(stop - pos):
                    return False
                ctx_off[i], ctx_len[i] = pos, np.int64(s)
                flags[i] |= HAS_CONTEXT
                pos += np.int64(s)
            elif f == OBJ_TS:
                if w != 0:
                    return False
                v, pos = _varint(buf, pos, stop)
                if pos < 0:
                    return False
                ts[i] = np.int64(v)  # two's complement, as protobuf's int64
                flags[i] |= HAS_TS
            else:
                pos = _skip(buf, pos, stop, w)
                if pos < 0:
                    return False
        if pos != stop:
            return False
        i += 1
    return i == n


@numba.njit(cache=True)
def _context_runs(buf, ctx_off, ctx_len):  # type: ignore[no-untyped-def]
    """(N,) bool: whether each object's context_name bytes differ from the previous object's."""
    n = len(ctx_off)
    new = np.ones(n, np.bool_)
    for i in range(1, n):
        a, b, la = ctx_off[i], ctx_off[i - 1], ctx_len[i]
        if la != ctx_len[i - 1]:
            continue
        same = True
        for k in range(la):
            if buf[a + k] != buf[b + k]:
                same = False
                break
        new[i] = not same
    return new


def decode_objects(data: bytes) -> dict[str, np.ndarray] | None:
    """Decodes ``Objects`` bytes into columns, or ``None`` where protobuf must decide.

    Returns:
        ``context_name`` (N,) object array of str; ``frame_timestamp_micros`` (N,) int64;
        ``score`` (N,) float32; ``type`` (N,) int64; ``boxes`` (N, 7) in our column order;
        ``motion`` (N, 4) speed_x, speed_y, accel_x, accel_y (NaN where not set); ``present``
        (N,) int64 bits ``HAS_*``. Unset scalars hold protobuf's defaults (0, "").
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    n = int(_count(buf))
    if n < 0:
        return None
    ts = np.zeros(n, np.int64)
    scores = np.zeros(n, np.float32)
    types = np.zeros(n, np.int64)
    boxes = np.zeros((n, 7), np.float64)
    motion = np.full((n, 4), np.nan)
    ctx_off = np.zeros(n, np.int64)
    ctx_len = np.zeros(n, np.int64)
    flags = np.zeros(n, np.int64)
    if not _decode(buf, n, ts, scores, types, boxes, motion, ctx_off, ctx_len, flags):
        return None
    new = _context_runs(buf, ctx_off, ctx_len)
    starts = np.flatnonzero(new)
    try:
        names = [data[o:o + s].decode("utf-8") for o, s in
                 zip(ctx_off[starts].tolist(), ctx_len[starts].tolist(), strict=True)]
    except UnicodeDecodeError:
        return None
    names_arr = np.empty(len(names), dtype=object)
    names_arr[:] = names
    contexts = names_arr[np.cumsum(new) - 1]
    return {"context_name": contexts, "frame_timestamp_micros": ts, "score": scores,
            "type": types, "boxes": boxes, "motion": motion, "present": flags}
