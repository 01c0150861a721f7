"""Waymo Open Dataset v2 Parquet components: ``lidar_box`` (labels) and ``vehicle_pose`` (poses).

A WOD v2 folder holds one sub-folder per component, each with Parquet files (normally one per
segment). Column names are those of the v2 format, e.g. ``key.segment_context_name`` and
``[LiDARBoxComponent].box.size.x``. Box sizes ``size.x/y/z`` are length (along the heading),
width and height; speeds and accelerations are ground-relative in the vehicle frame and may be
null, which stays null. Type enum and difficulty levels are the same as ours.

Readers select only the columns they need, validate them where they enter (errors name the
Parquet file, the v2 column and the row within that file) and return our tables.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from sttrack.data.io import BoxTable, column_as
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.geometry.transforms import wrap_angle
from sttrack.types import ObjectType

SEGMENT = "key.segment_context_name"
TIMESTAMP = "key.frame_timestamp_micros"
OBJECT_ID = "key.laser_object_id"
_BOX = "[LiDARBoxComponent]."
LIDAR_BOX_BOX_COLUMNS: tuple[str, ...] = tuple(
    _BOX + c
    for c in ("box.center.x", "box.center.y", "box.center.z", "box.size.x", "box.size.y",
              "box.size.z", "box.heading")
)
"""v2 columns of our 7 box columns, in our order (size.x = length, size.y = width)."""
LIDAR_BOX_MOTION_COLUMNS: tuple[str, ...] = tuple(
    _BOX + c for c in ("speed.x", "speed.y", "acceleration.x", "acceleration.y"))
LIDAR_BOX_TYPE = _BOX + "type"
LIDAR_BOX_POINTS = _BOX + "num_lidar_points_in_box"
LIDAR_BOX_DIFFICULTY = _BOX + "difficulty_level.tracking"
LIDAR_BOX_COLUMNS: tuple[str, ...] = (
    SEGMENT, TIMESTAMP, OBJECT_ID, *LIDAR_BOX_BOX_COLUMNS, LIDAR_BOX_TYPE,
    *LIDAR_BOX_MOTION_COLUMNS, LIDAR_BOX_POINTS, LIDAR_BOX_DIFFICULTY,
)
"""Every ``lidar_box`` column we read."""
VEHICLE_POSE_TRANSFORM = "[VehiclePoseComponent].world_from_vehicle.transform"
VEHICLE_POSE_COLUMNS: tuple[str, ...] = (SEGMENT, TIMESTAMP, VEHICLE_POSE_TRANSFORM)
"""Every ``vehicle_pose`` column we read."""

_VALID_TYPES = np.array([t.value for t in ObjectType])


def _first(mask: np.ndarray) -> int | None:
    return int(np.flatnonzero(mask)[0]) if mask.any() else None


def _check_columns(path: Path, columns: tuple[str, ...]) -> None:
    """Checks that a Parquet file is readable and has the given columns."""
    try:
        names = pq.read_schema(path).names
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"not a readable Parquet file ({msg})", path=path) from None
    missing = [c for c in columns if c not in names]
    if missing:
        raise InputError("missing column (is this a WOD v2 component file?)", path=path,
                         column=missing[0])


def _read(path: Path, columns: tuple[str, ...]) -> pa.Table:
    """Reads the given columns of a Parquet file; a missing column names the file and column."""
    _check_columns(path, columns)
    try:
        return pq.read_table(path, columns=list(columns))
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"not a readable Parquet file ({msg})", path=path) from None


def _required(table: pa.Table, name: str, target: pa.DataType, path: Path) -> np.ndarray:
    col = column_as(table, name, target, path)
    if col.null_count:
        raise InputError("null value", path=path, column=name,
                         row=_first(col.is_null().to_numpy(zero_copy_only=False)))
    return np.asarray(col.to_numpy(zero_copy_only=False))


def _float(table: pa.Table, name: str, path: Path, nullable: bool) -> np.ndarray:
    if not nullable:
        values = _required(table, name, pa.float64(), path).astype(np.float64)
        bad = ~np.isfinite(values)
    else:
        col = column_as(table, name, pa.float64(), path)
        values = np.asarray(pc.fill_null(col, np.nan).to_numpy(), np.float64)
        bad = np.isinf(values)
    if (r := _first(bad)) is not None:
        raise InputError(f"non-finite value {values[r]}", path=path, column=name, row=r)
    return values


def segment_files(folder: Path, columns: tuple[str, ...]) -> dict[str, list[Path]]:
    """Maps each segment name to the component files that hold rows of it.

    Reads only the segment-name column of every file (and the schema, to fail early on a file
    with a missing column).

    Args:
        folder: a component folder, e.g. ``DIR/lidar_box``.
        columns: the columns every file must have.

    Returns:
        Sorted segment names -> their files, sorted.
    """
    files = sorted(p for p in folder.glob("*.parquet") if not p.name.startswith("."))
    if not files:
        raise InputError("no .parquet file", path=folder)
    index: dict[str, list[Path]] = defaultdict(list)
    for path in files:
        _check_columns(path, columns)
        seg = _required(_read(path, (SEGMENT,)), SEGMENT, pa.string(), path)
        for name in sorted(set(seg.tolist())):
            if not name or "/" in name or "\\" in name or name.startswith("."):
                raise InputError(f"segment name {name!r} cannot be a file name", path=path,
                                 column=SEGMENT, row=_first(seg == name))
            index[name].append(path)
    return dict(sorted(index.items()))


def _segment_rows(path: Path, columns: tuple[str, ...], segment: str) -> tuple[pa.Table, np.ndarray]:
    """The rows of one segment in one file, and their row numbers in the file."""
    table = _read(path, columns)
    seg = table.column(SEGMENT).cast(pa.string()).to_numpy(zero_copy_only=False)
    rows = np.flatnonzero(seg == segment)
    if len(rows) == len(table):
        return table, rows
    return table.take(pa.array(rows)), rows


def read_vehicle_pose(paths: list[Path], segment: str) -> tuple[np.ndarray, np.ndarray]:
    """Reads one segment's ego poses from ``vehicle_pose`` files.

    Args:
        paths: the files holding rows of the segment.
        segment: its name.

    Returns:
        (F,) strictly increasing timestamps and (F, 4, 4) ``world_from_vehicle``.

    Raises:
        InputError: null or non-16-value transforms, non-rigid transforms, duplicate frames.
    """
    all_ts: list[np.ndarray] = []
    all_poses: list[np.ndarray] = []
    where: list[tuple[Path, int]] = []
    for path in paths:
        table, rows = _segment_rows(path, VEHICLE_POSE_COLUMNS, segment)
        ts = _required(table, TIMESTAMP, pa.int64(), path).astype(np.int64)
        col = table.column(VEHICLE_POSE_TRANSFORM)
        if not (pa.types.is_list(col.type) or pa.types.is_large_list(col.type)
                or pa.types.is_fixed_size_list(col.type)):
            raise InputError(f"has type {col.type}, expected a list of 16 doubles", path=path,
                             column=VEHICLE_POSE_TRANSFORM)
        if col.null_count:
            r = _first(col.is_null().to_numpy(zero_copy_only=False))
            raise InputError("null value", path=path, column=VEHICLE_POSE_TRANSFORM,
                             row=int(rows[r]))
        lengths = np.asarray(pc.list_value_length(col).to_numpy(zero_copy_only=False))
        if (r := _first(lengths != 16)) is not None:
            raise InputError(f"transform has {lengths[r]} values, expected 16 (row-major 4x4)",
                             path=path, column=VEHICLE_POSE_TRANSFORM, row=int(rows[r]))
        flat = pc.list_flatten(col).cast(pa.float64()).to_numpy(zero_copy_only=False)
        poses = np.asarray(flat, np.float64).reshape(-1, 4, 4)
        rot = poses[:, :3, :3]
        bad = ~np.isfinite(poses).all(axis=(1, 2))
        bad |= np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1, initial=0) > 1e-9
        with np.errstate(invalid="ignore"):
            bad |= np.abs(np.einsum("nij,nkj->nik", rot, rot) - np.eye(3)).max(
                axis=(1, 2), initial=0) > 1e-6
        if (r := _first(bad)) is not None:
            raise InputError("not a rigid transform (row-major 4x4 with orthonormal rotation)",
                             path=path, column=VEHICLE_POSE_TRANSFORM, row=int(rows[r]))
        all_ts.append(ts)
        all_poses.append(poses)
        where.extend((path, int(r)) for r in rows)
    ts = np.concatenate(all_ts)
    poses = np.concatenate(all_poses)
    order = np.argsort(ts, kind="stable")
    dup = np.flatnonzero(np.diff(ts[order]) == 0)
    if len(dup):
        path, r = where[int(order[dup[0] + 1])]
        raise InputError(f"duplicate pose for frame {ts[order][dup[0]]} of segment {segment!r}",
                         path=path, column=TIMESTAMP, row=r)
    return ts[order], poses[order]


def read_lidar_box(paths: list[Path], segment: str, frame_ts: np.ndarray) -> BoxTable:
    """Reads one segment's ground-truth boxes from ``lidar_box`` files as a labels table.

    Args:
        paths: the files holding rows of the segment.
        segment: its name.
        frame_ts: (F,) the segment's frame timestamps (from its poses).

    Returns:
        The labels, sorted by timestamp (file order kept within a frame).

    Raises:
        InputError: missing or null required values, non-finite boxes, non-positive sizes,
            unknown types, bad difficulty, negative point counts, an id repeated within a class
            and frame, or a
            box at a timestamp that has no pose.
    """
    parts = []
    for path in paths:
        table, rows = _segment_rows(path, LIDAR_BOX_COLUMNS, segment)
        n = len(table)
        ts = _required(table, TIMESTAMP, pa.int64(), path).astype(np.int64)
        ids = np.asarray(_required(table, OBJECT_ID, pa.string(), path), dtype=object)
        boxes = np.stack([_float(table, c, path, nullable=False) for c in LIDAR_BOX_BOX_COLUMNS],
                         axis=1).reshape(n, 7)
        motion = np.stack([_float(table, c, path, nullable=True) for c in LIDAR_BOX_MOTION_COLUMNS],
                          axis=1).reshape(n, 4)
        types = _required(table, LIDAR_BOX_TYPE, pa.int64(), path).astype(np.int64)
        points = _required(table, LIDAR_BOX_POINTS, pa.int64(), path).astype(np.int64)
        diff_col = column_as(table, LIDAR_BOX_DIFFICULTY, pa.int64(), path)
        difficulty = np.asarray(pc.fill_null(diff_col, 0).to_numpy(), np.int64)  # null: unset

        def fail(mask: np.ndarray, message: str, column: str, path: Path = path,
                 rows: np.ndarray = rows) -> None:
            if (r := _first(mask)) is not None:
                raise InputError(message.format(r=r), path=path, column=column, row=int(rows[r]))

        for j, c in enumerate(LIDAR_BOX_BOX_COLUMNS[3:6]):
            fail(boxes[:, 3 + j] <= 0, "non-positive size", c)
        fail(~np.isin(types, _VALID_TYPES), "unknown object type (Waymo enum: 0 unknown, "
             "1 vehicle, 2 pedestrian, 3 sign, 4 cyclist)", LIDAR_BOX_TYPE)
        fail(points < 0, "negative point count", LIDAR_BOX_POINTS)
        fail(~np.isin(difficulty, [0, 1, 2]), "difficulty not in 0, 1, 2", LIDAR_BOX_DIFFICULTY)
        fail(~np.isin(ts, frame_ts), "box at a timestamp that has no vehicle_pose", TIMESTAMP)
        parts.append((path, rows, ts, ids, boxes, motion, types, points, difficulty))

    ts = np.concatenate([p[2] for p in parts])
    ids = np.concatenate([p[3] for p in parts])
    boxes = np.concatenate([p[4] for p in parts])
    motion = np.concatenate([p[5] for p in parts])
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    types = np.concatenate([p[6] for p in parts])
    if len(ts) > 1:
        # Ids are unique within a class and frame (the same id on two classes is two objects).
        order = np.lexsort((ids.astype(str), types, ts))
        ts_o, ty_o, id_o = ts[order], types[order], ids[order]
        same = (ts_o[1:] == ts_o[:-1]) & (ty_o[1:] == ty_o[:-1]) & (id_o[1:] == id_o[:-1])
        if same.any():
            k = int(order[1:][same].min())
            where = [(p[0], int(r)) for p in parts for r in p[1]]
            raise InputError(f"duplicate object id {ids[k]!r} within type {int(types[k])} and "
                             f"frame {ts[k]}", path=where[k][0], column=OBJECT_ID, row=where[k][1])
    return BoxTable.from_columns(
        TableKind.LABELS, ts, boxes, types,
        speed=motion[:, :2], accel=motion[:, 2:], object_ids=ids,
        num_lidar_points=np.concatenate([p[7] for p in parts]),
        difficulty=np.concatenate([p[8] for p in parts]),
    )
