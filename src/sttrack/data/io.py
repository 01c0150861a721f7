"""Reading and writing the dataset and tracks folders of DESIGN §3, with validation at the boundary.

A dataset folder holds ``labels/``, ``detections/`` and ``poses/`` with one Parquet file per
segment; a tracks folder holds ``<segment>.parquet`` files of the tracks table. Every reader checks
the schema and values once (missing columns, wrong types, nulls, NaN boxes, non-positive sizes,
unknown types, scores outside [0, 1], unsorted timestamps, duplicate ids) and raises
:class:`~sttrack.errors.InputError` naming the file, the column and the row. Every writer writes to
a temporary name in the same folder and renames, so no reader ever sees a half-written file.

In memory a table is a :class:`BoxTable`: struct-of-arrays over its rows, sorted by timestamp.
Null motion values are NaN; a null embedding is a row of NaN.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sttrack.data import arrow_numpy
from sttrack.data.schema import SIM_PREFIX, TableKind, features_type, schema_for
from sttrack.errors import InputError
from sttrack.geometry.transforms import wrap_angle
from sttrack.types import BOX_COLUMNS, Float32Array, FloatArray, IntArray, ObjectType, StrArray

_VALID_TYPES = np.array([t.value for t in ObjectType], dtype=np.int8)


@dataclasses.dataclass(frozen=True, eq=False)
class BoxTable:
    """Rows of a labels, detections or tracks table (one segment, or one frame of it).

    Rows are sorted by ``timestamps_micros`` (stable, so file order is kept within a frame).
    Optional columns are ``None`` when the table kind has no such column.

    Attributes:
        timestamps_micros: (R,) int64.
        boxes: (R, 7) float64 x, y, z, length, width, height, heading (vehicle frame).
        types: (R,) int8 :class:`~sttrack.types.ObjectType` values.
        speed: (R, 2) float64 ground-relative velocity in the vehicle frame; NaN where null.
        accel: (R, 2) float64 ground-relative acceleration in the vehicle frame; NaN where null.
        object_ids: (R,) object array of str (labels, tracks).
        scores: (R,) float32 in [0, 1] (detections, tracks).
        features: (R, F) float32 appearance embeddings (detections); a null row is all NaN.
        num_lidar_points: (R,) int32 (labels).
        difficulty: (R,) int8 :class:`~sttrack.types.Difficulty` values (labels).
        extra: simulator diagnostic columns (``sim_*``), (R, ...) arrays.
    """

    timestamps_micros: IntArray
    boxes: FloatArray
    types: np.ndarray
    speed: FloatArray
    accel: FloatArray
    object_ids: StrArray | None = None
    scores: Float32Array | None = None
    features: Float32Array | None = None
    num_lidar_points: np.ndarray | None = None
    difficulty: np.ndarray | None = None
    extra: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.timestamps_micros)

    @property
    def feature_valid(self) -> np.ndarray:
        """(R,) bool: whether each row has an appearance embedding."""
        if self.features is None or self.features.shape[1] == 0:
            return np.zeros(len(self), dtype=bool)
        valid = np.asarray(~np.isnan(self.features).any(axis=1))
        return valid

    def take(self, index: np.ndarray | slice) -> BoxTable:
        """Returns the rows selected by an index array, boolean mask or slice."""
        if isinstance(index, np.ndarray) and index.dtype == np.bool_:
            if index.shape != (len(self),):
                raise IndexError(f"boolean index of shape {index.shape} for {len(self)} rows")
            index = np.flatnonzero(index)  # once, not once per column (half the time)
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "extra":
                changes["extra"] = {k: v[index] for k, v in value.items()}
            elif value is not None:
                changes[f.name] = value[index]
        return dataclasses.replace(self, **changes)

    @classmethod
    def empty(cls, kind: TableKind, feature_dim: int = 0) -> BoxTable:
        """An empty table of the given kind."""
        return cls.from_columns(kind, np.zeros(0, np.int64), np.zeros((0, 7)), np.zeros(0, np.int8),
                                feature_dim=feature_dim)

    @classmethod
    def from_columns(
        cls,
        kind: TableKind,
        timestamps_micros: Sequence[int] | np.ndarray,
        boxes: np.ndarray,
        types: Sequence[int] | np.ndarray,
        *,
        speed: np.ndarray | None = None,
        accel: np.ndarray | None = None,
        object_ids: Sequence[str] | np.ndarray | None = None,
        scores: np.ndarray | None = None,
        features: np.ndarray | None = None,
        feature_dim: int = 0,
        num_lidar_points: np.ndarray | None = None,
        difficulty: np.ndarray | None = None,
        extra: dict[str, np.ndarray] | None = None,
    ) -> BoxTable:
        """Builds a table with the right dtypes, filling the columns its kind needs.

        Missing motion columns become NaN (null), missing scores 1, missing ids empty strings,
        missing point counts 0 and missing difficulties UNSET; rows are sorted by timestamp.
        """
        n = len(timestamps_micros)
        ts = np.asarray(timestamps_micros, dtype=np.int64).reshape(n)
        nan2 = np.full((n, 2), np.nan)
        table = cls(
            timestamps_micros=ts,
            boxes=np.asarray(boxes, dtype=np.float64).reshape(n, 7),
            types=np.asarray(types, dtype=np.int8).reshape(n),
            speed=nan2.copy() if speed is None else np.asarray(speed, np.float64).reshape(n, 2),
            accel=nan2.copy() if accel is None else np.asarray(accel, np.float64).reshape(n, 2),
        )
        changes: dict[str, object] = {}
        if kind in (TableKind.LABELS, TableKind.TRACKS):
            ids = [""] * n if object_ids is None else [str(i) for i in object_ids]
            changes["object_ids"] = np.array(ids, dtype=object).reshape(n)
        if kind in (TableKind.DETECTIONS, TableKind.TRACKS):
            changes["scores"] = (
                np.ones(n, np.float32) if scores is None else np.asarray(scores, np.float32)
            )
        if kind is TableKind.DETECTIONS:
            if features is None:
                features = np.full((n, feature_dim), np.nan, dtype=np.float32)
            feats = np.asarray(features, np.float32)
            # reshape(0, -1) is ambiguous for an empty table: keep the given width then.
            width = feats.shape[-1] if feats.ndim == 2 else (feature_dim if n == 0 else -1)
            changes["features"] = feats.reshape(n, width)
        if kind is TableKind.LABELS:
            changes["num_lidar_points"] = (
                np.zeros(n, np.int32)
                if num_lidar_points is None
                else np.asarray(num_lidar_points, np.int32)
            )
            changes["difficulty"] = (
                np.zeros(n, np.int8) if difficulty is None else np.asarray(difficulty, np.int8)
            )
        changes["extra"] = dict(extra or {})
        table = dataclasses.replace(table, **changes)  # type: ignore[arg-type]
        order = np.argsort(ts, kind="stable")
        if np.any(order != np.arange(n)):
            table = table.take(order)
        return table

    def frame_bounds(self, timestamps_micros: np.ndarray) -> np.ndarray:
        """Row ranges of each frame.

        Args:
            timestamps_micros: (F,) sorted frame timestamps.

        Returns:
            (F + 1,) offsets: frame i holds rows ``[offsets[i], offsets[i + 1])``.
        """
        starts = np.searchsorted(self.timestamps_micros, timestamps_micros, side="left")
        ends = np.searchsorted(self.timestamps_micros, timestamps_micros, side="right")
        if len(timestamps_micros) and (np.any(starts[1:] != ends[:-1]) or ends[-1] != len(self)
                                       or starts[0] != 0):
            raise ValueError("table has rows at timestamps that are not frames")
        return np.concatenate([starts[:1], ends]) if len(timestamps_micros) else np.zeros(1, int)


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One frame of a segment, struct-of-arrays.

    Attributes:
        segment: segment name.
        index: 0-based frame index within the segment.
        timestamp_micros: frame time.
        world_from_vehicle: (4, 4) ego pose.
        detections: the frame's detections (possibly empty).
        labels: the frame's ground truth, ``None`` for unlabeled data.
    """

    segment: str
    index: int
    timestamp_micros: int
    world_from_vehicle: FloatArray
    detections: BoxTable
    labels: BoxTable | None


@dataclasses.dataclass(frozen=True, eq=False)
class Segment:
    """A whole segment: its frames (from the poses table) and the rows of its tables.

    Attributes:
        name: segment name.
        timestamps_micros: (F,) strictly increasing frame timestamps.
        world_from_vehicle: (F, 4, 4) ego poses.
        detections: all detections of the segment.
        labels: all ground truth, ``None`` for unlabeled data.
    """

    name: str
    timestamps_micros: IntArray
    world_from_vehicle: FloatArray
    detections: BoxTable
    labels: BoxTable | None = None

    def __len__(self) -> int:
        return len(self.timestamps_micros)

    def frames(self) -> Iterator[Frame]:
        """Yields the frames in timestamp order."""
        det_bounds = self.detections.frame_bounds(self.timestamps_micros)
        lab_bounds = None if self.labels is None else self.labels.frame_bounds(
            self.timestamps_micros)
        for i, ts in enumerate(self.timestamps_micros):
            labels = None
            if self.labels is not None and lab_bounds is not None:
                labels = self.labels.take(slice(lab_bounds[i], lab_bounds[i + 1]))
            yield Frame(
                segment=self.name,
                index=i,
                timestamp_micros=int(ts),
                world_from_vehicle=self.world_from_vehicle[i],
                detections=self.detections.take(slice(det_bounds[i], det_bounds[i + 1])),
                labels=labels,
            )


# ---------------------------------------------------------------------------------------------
# Writing


def umask_mode(directory: bool = False) -> int:
    """The permission bits ``open()`` / ``mkdir()`` would give a new file or folder.

    ``tempfile.mkstemp`` / ``mkdtemp`` create 0600 / 0700 entries; atomic writers chmod their
    temporary file to this before the rename, so outputs are as readable as any other file.
    """
    mask = os.umask(0)
    os.umask(mask)
    return (0o777 if directory else 0o666) & ~mask


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yields a temporary path beside ``path``; renames it to ``path`` when the block succeeds.

    For writers that take a file name (Parquet, ``np.savez``, ...). The temporary file has the
    usual permissions (:func:`umask_mode`). On any exception (Ctrl-C included) it is removed, so
    ``path`` is either the complete new file or untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, umask_mode())
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Opens a temporary file in ``path``'s folder; renames it to ``path`` when the block succeeds.

    As :func:`atomic_path`; ``mode`` is ``"w"`` (UTF-8 text) or ``"wb"``.
    """
    encoding = None if "b" in mode else "utf-8"
    with atomic_path(path) as tmp, open(tmp, mode, encoding=encoding) as f:
        yield f


def write_text_atomic(path: Path, text: str) -> None:
    """Writes a UTF-8 text file under a temporary name in the target folder, then renames it."""
    with atomic_open(path) as f:
        f.write(text)


def atomic_write_table(table: pa.Table, path: Path) -> None:
    """Writes a Parquet file under a temporary name in the target folder, then renames it."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def _nullable(values: np.ndarray) -> pa.Array:
    return pa.array(values, type=pa.float64(), from_pandas=True)  # NaN -> null


def to_arrow(kind: TableKind, segment: str, table: BoxTable) -> pa.Table:
    """Converts a :class:`BoxTable` to an Arrow table with the exact schema of its kind."""
    n = len(table)
    feature_dim = 0 if table.features is None else table.features.shape[1]
    schema = schema_for(kind, feature_dim)
    cols: dict[str, pa.Array] = {
        "segment": pa.array([segment] * n, pa.string()),
        "timestamp_micros": pa.array(table.timestamps_micros, pa.int64()),
    }
    if table.object_ids is not None and kind in (TableKind.LABELS, TableKind.TRACKS):
        cols["object_id"] = pa.array(table.object_ids.astype(str), pa.string())
    cols["type"] = pa.array(table.types.astype(np.int8), pa.int8())
    for j, c in enumerate(BOX_COLUMNS):
        cols[c] = pa.array(table.boxes[:, j], pa.float64())
    if kind in (TableKind.DETECTIONS, TableKind.TRACKS):
        assert table.scores is not None
        cols["score"] = pa.array(table.scores.astype(np.float32), pa.float32())
    cols["speed_x"] = _nullable(table.speed[:, 0])
    cols["speed_y"] = _nullable(table.speed[:, 1])
    cols["accel_x"] = _nullable(table.accel[:, 0])
    cols["accel_y"] = _nullable(table.accel[:, 1])
    if kind is TableKind.LABELS:
        assert table.num_lidar_points is not None and table.difficulty is not None
        cols["num_lidar_points"] = pa.array(table.num_lidar_points.astype(np.int32), pa.int32())
        cols["difficulty"] = pa.array(table.difficulty.astype(np.int8), pa.int8())
    if kind is TableKind.DETECTIONS:
        if feature_dim == 0:
            # No embeddings (e.g. WOD prediction files): an all-null size-0 list column.
            # pyarrow rejects FixedSizeListArray.from_arrays(..., 0), so build the nulls directly.
            cols["features"] = pa.nulls(n, features_type(0))
        else:
            feats = table.features
            flat = pa.array(np.ascontiguousarray(feats, dtype=np.float32).reshape(-1), pa.float32())
            arr = pa.FixedSizeListArray.from_arrays(flat, feature_dim)
            valid = table.feature_valid
            if not valid.all():
                arr = pa.FixedSizeListArray.from_arrays(flat, feature_dim, mask=pa.array(~valid))
            cols["features"] = arr.cast(features_type(feature_dim))
    arrays = [cols[f.name] for f in schema]
    out = pa.Table.from_arrays(arrays, schema=schema)
    for name, values in sorted(table.extra.items()):
        if not name.startswith(SIM_PREFIX):
            raise ValueError(f"extra column {name!r} must start with {SIM_PREFIX!r}")
        v = np.asarray(values)
        col = (pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), v.shape[1])
               if v.ndim == 2 else pa.array(v))
        out = out.append_column(name, col)
    return out


def poses_to_arrow(segment: str, timestamps_micros: np.ndarray, poses: np.ndarray) -> pa.Table:
    """The poses table of one segment, exact schema."""
    n = len(timestamps_micros)
    flat = pa.array(np.ascontiguousarray(poses, np.float64).reshape(-1), pa.float64())
    return pa.Table.from_arrays(
        [
            pa.array([segment] * n, pa.string()),
            pa.array(np.asarray(timestamps_micros, np.int64), pa.int64()),
            pa.FixedSizeListArray.from_arrays(flat, 16),
        ],
        schema=schema_for(TableKind.POSES),
    )


def write_table(path: str | Path, kind: TableKind, segment: str, table: BoxTable) -> None:
    """Writes one segment's labels, detections or tracks table atomically."""
    atomic_write_table(to_arrow(kind, segment, table), Path(path))


# ---------------------------------------------------------------------------------------------
# Reading and validation


def _first_row(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def column_as(table: pa.Table, name: str, expected: pa.DataType, path: Path) -> pa.ChunkedArray:
    """One column of a table, safely cast to ``expected``; names file and column when it cannot be."""
    if name not in table.column_names:
        raise InputError("missing column", path=path, column=name)
    col = table.column(name)
    if col.type == expected:
        return col
    try:
        return col.cast(expected, safe=True)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        raise InputError(f"has type {col.type}, expected {expected}", path=path,
                         column=name) from None


def _no_nulls(col: pa.ChunkedArray, name: str, path: Path) -> None:
    if col.null_count:
        raise InputError("null value", path=path, column=name,
                         row=_first_row(arrow_numpy.is_null(col)))


def _float_column(table: pa.Table, name: str, path: Path, nullable: bool) -> np.ndarray:
    col = column_as(table, name, pa.float64(), path)
    if not nullable:
        _no_nulls(col, name, path)
    values = arrow_numpy.to_numpy(col)  # float64, NaN where null
    bad = ~np.isfinite(values) if not nullable else np.isinf(values)
    if bad.any():
        raise InputError(f"non-finite value {values[bad][0]}", path=path, column=name,
                         row=_first_row(bad))
    return values


def _read_parquet(path: Path) -> pa.Table:
    # ParquetFile.read, unlike pq.read_table, does not import pandas (~0.2 s per process).
    try:
        with pq.ParquetFile(path) as f:
            return f.read()
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"not a readable Parquet file ({msg})", path=path) from None


def _check_segment(table: pa.Table, path: Path, segment: str | None) -> str:
    col = column_as(table, "segment", pa.string(), path)
    _no_nulls(col, "segment", path)
    name = segment if segment is not None else path.stem
    if len(col):
        bad = ~arrow_numpy.equals(col, name)
        if bad.any():
            r = _first_row(bad)
            raise InputError(f"segment {col[r].as_py()!r} differs from the file's segment "
                             f"{name!r}", path=path, column="segment", row=r)
    return name


def _timestamps(table: pa.Table, path: Path, strict: bool) -> np.ndarray:
    col = column_as(table, "timestamp_micros", pa.int64(), path)
    _no_nulls(col, "timestamp_micros", path)
    ts = arrow_numpy.numbers(col)
    step = np.diff(ts)
    bad = step <= 0 if strict else step < 0
    if bad.any():
        what = "not strictly increasing" if strict else "not sorted (decreases)"
        raise InputError(f"timestamps are {what}", path=path, column="timestamp_micros",
                         row=_first_row(bad) + 1)
    return ts


def read_poses(path: str | Path, segment: str | None = None) -> tuple[str, np.ndarray, np.ndarray]:
    """Reads and validates a poses table.

    Returns:
        The segment name, (F,) strictly increasing timestamps and (F, 4, 4) ``world_from_vehicle``.
    """
    path = Path(path)
    table = _read_parquet(path)
    name = _check_segment(table, path, segment)
    ts = _timestamps(table, path, strict=True)
    col = column_as(table, "world_from_vehicle", pa.list_(pa.float64(), 16), path)
    _no_nulls(col, "world_from_vehicle", path)
    poses = arrow_numpy.list_values(col).reshape(-1, 4, 4)  # 16 per row: column_as cast it
    bad = ~np.isfinite(poses).all(axis=(1, 2)) | np.any(
        np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]) > 1e-9, axis=1)
    rot = poses[:, :3, :3]
    bad |= np.abs(np.einsum("nij,nkj->nik", rot, rot) - np.eye(3)).max(axis=(1, 2), initial=0) > 1e-6
    if bad.any():
        raise InputError("not a rigid transform (row-major 4x4 with orthonormal rotation)",
                         path=path, column="world_from_vehicle", row=_first_row(bad))
    return name, ts, poses


def read_table(path: str | Path, kind: TableKind, segment: str | None = None) -> BoxTable:
    """Reads and validates one segment's labels, detections or tracks table.

    Args:
        path: the Parquet file.
        kind: which table it is.
        segment: expected segment name (default: the file's stem).

    Returns:
        The rows, sorted by timestamp. Duplicate track ids within a class and frame are
        allowed here (the evaluator warns and, at each score cutoff, uses the first row passing
        it); a label id repeated within a class and frame is an error (the same id on two
        classes is two objects, as in Waymo's per-class evaluation).

    Raises:
        InputError: naming file, column and row of the first violation.
    """
    path = Path(path)
    if kind is TableKind.POSES:
        raise ValueError("use read_poses for poses")
    table = _read_parquet(path)
    _check_segment(table, path, segment)
    ts = _timestamps(table, path, strict=False)
    n = len(ts)
    boxes = np.stack([_float_column(table, c, path, nullable=False) for c in BOX_COLUMNS], axis=1
                     ) if n else np.zeros((0, 7))
    if n == 0:
        for c in BOX_COLUMNS:
            column_as(table, c, pa.float64(), path)
    sizes = boxes[:, 3:6]
    bad = np.asarray((sizes <= 0).any(axis=1))
    if bad.any():
        r = _first_row(bad)
        c = BOX_COLUMNS[3 + int(np.argmax(sizes[r] <= 0))]
        raise InputError(f"non-positive size {boxes[r, BOX_COLUMNS.index(c)]}", path=path,
                         column=c, row=r)
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    type_col = column_as(table, "type", pa.int8(), path)
    _no_nulls(type_col, "type", path)
    types = arrow_numpy.numbers(type_col)
    bad = ~np.isin(types, _VALID_TYPES)
    if bad.any():
        raise InputError(f"unknown object type {types[bad][0]} (Waymo enum: 0 unknown, "
                         "1 vehicle, 2 pedestrian, 3 sign, 4 cyclist)", path=path, column="type",
                         row=_first_row(bad))
    motion = [_float_column(table, c, path, nullable=True)
              for c in ("speed_x", "speed_y", "accel_x", "accel_y")]
    kwargs: dict[str, object] = {}
    if kind in (TableKind.LABELS, TableKind.TRACKS):
        id_col = column_as(table, "object_id", pa.string(), path)
        _no_nulls(id_col, "object_id", path)
        ids = arrow_numpy.strings(id_col)
        if kind is TableKind.LABELS:
            _check_unique_ids(ts, types, ids, path)
        kwargs["object_ids"] = ids
    if kind in (TableKind.DETECTIONS, TableKind.TRACKS):
        score_col = column_as(table, "score", pa.float32(), path)
        _no_nulls(score_col, "score", path)
        scores = arrow_numpy.numbers(score_col)
        bad = ~((scores >= 0) & (scores <= 1))
        if bad.any():
            raise InputError(f"score {scores[bad][0]} outside [0, 1]", path=path, column="score",
                             row=_first_row(bad))
        kwargs["scores"] = scores
    if kind is TableKind.DETECTIONS:
        kwargs["features"] = _read_features(table, path)
    if kind is TableKind.LABELS:
        pts = column_as(table, "num_lidar_points", pa.int32(), path)
        _no_nulls(pts, "num_lidar_points", path)
        points = arrow_numpy.numbers(pts)
        kwargs["num_lidar_points"] = points
        diff = column_as(table, "difficulty", pa.int8(), path)
        _no_nulls(diff, "difficulty", path)
        d = arrow_numpy.numbers(diff)
        bad = ~np.isin(d, [0, 1, 2])
        if bad.any():
            raise InputError(f"difficulty {d[bad][0]} not in 0, 1, 2", path=path,
                             column="difficulty", row=_first_row(bad))
        kwargs["difficulty"] = d
        negative: np.ndarray = points < 0
        if negative.any():
            raise InputError("negative point count", path=path, column="num_lidar_points",
                             row=_first_row(negative))
    extra = {}
    for name in table.column_names:
        if name.startswith(SIM_PREFIX):
            col = table.column(name)
            if pa.types.is_fixed_size_list(col.type):
                extra[name] = arrow_numpy.list_values(col)
            else:
                extra[name] = arrow_numpy.to_numpy(col)
    return BoxTable(
        timestamps_micros=ts.astype(np.int64),
        boxes=boxes,
        types=types,
        speed=np.stack(motion[:2], axis=1).reshape(n, 2),
        accel=np.stack(motion[2:], axis=1).reshape(n, 2),
        extra=extra,
        **kwargs,  # type: ignore[arg-type]
    )


def _read_features(table: pa.Table, path: Path) -> np.ndarray:
    if "features" not in table.column_names:
        raise InputError("missing column", path=path, column="features")
    col = table.column("features")
    n = len(col)
    if pa.types.is_null(col.type):
        return np.full((n, 0), np.nan, np.float32)
    if not pa.types.is_fixed_size_list(col.type):
        raise InputError(f"has type {col.type}, expected fixed_size_list<float32>", path=path,
                         column="features")
    dim = col.type.list_size
    valid = ~arrow_numpy.is_null(col)
    out = np.full((n, dim), np.nan, np.float32)
    if dim and valid.any():
        if col.type.value_type != pa.float32():
            col = column_as(table, "features", features_type(dim), path)
        out[valid] = arrow_numpy.list_values(col)[valid]
        bad = valid & ~np.isfinite(out).all(axis=1)
        if bad.any():
            raise InputError("non-finite embedding value", path=path, column="features",
                             row=_first_row(bad))
    return out


def _check_unique_ids(ts: np.ndarray, types: np.ndarray, ids: np.ndarray, path: Path) -> None:
    """Label ids are unique within a class and frame (Waymo's per-breakdown LOG(FATAL))."""
    if len(ts) < 2:
        return
    order = np.lexsort((ids.astype(str), types, ts))
    ts_o, ty_o, id_o = ts[order], types[order], ids[order]
    same = (ts_o[1:] == ts_o[:-1]) & (ty_o[1:] == ty_o[:-1]) & (id_o[1:] == id_o[:-1])
    if same.any():
        r = int(order[1:][same].min())
        raise InputError(f"duplicate object_id {ids[r]!r} within type {int(types[r])} and frame "
                         f"{ts[r]}", path=path, column="object_id", row=r)


# ---------------------------------------------------------------------------------------------
# Folders


class DatasetFolder:
    """A dataset folder: ``labels/``, ``detections/`` and ``poses/`` with a file per segment.

    Args:
        root: the folder.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, kind: TableKind, segment: str) -> Path:
        """The file of one table of one segment."""
        return self.root / kind.value / f"{segment}.parquet"

    def segment_names(self) -> list[str]:
        """Segment names (from ``poses/``), sorted.

        Raises:
            InputError: if the folder or its ``poses/`` is missing or empty.
        """
        poses = self.root / TableKind.POSES.value
        if not self.root.is_dir():
            raise InputError("dataset folder not found", path=self.root)
        if not poses.is_dir():
            raise InputError("not a dataset folder (no poses/ sub-folder)", path=self.root)
        names = sorted(p.stem for p in poses.glob("*.parquet") if not p.name.startswith("."))
        if not names:
            raise InputError("no segments (poses/ holds no .parquet file)", path=poses)
        return names

    @property
    def has_labels(self) -> bool:
        """Whether the folder holds ground truth."""
        return (self.root / TableKind.LABELS.value).is_dir()

    def read_segment(self, name: str, labels: bool = True, detections: bool = True) -> Segment:
        """Reads and validates one segment.

        Args:
            name: segment name.
            labels: read the labels if the folder has them.
            detections: read the detections (else an empty table).
        """
        seg, ts, poses = read_poses(self.path(TableKind.POSES, name), name)
        det = (
            read_table(self.path(TableKind.DETECTIONS, name), TableKind.DETECTIONS, name)
            if detections
            else BoxTable.empty(TableKind.DETECTIONS)
        )
        _check_frames(det, ts, self.path(TableKind.DETECTIONS, name))
        lab = None
        if labels and self.has_labels:
            lab = read_table(self.path(TableKind.LABELS, name), TableKind.LABELS, name)
            _check_frames(lab, ts, self.path(TableKind.LABELS, name))
        return Segment(name=seg, timestamps_micros=ts, world_from_vehicle=poses, detections=det,
                       labels=lab)

    def segments(self, labels: bool = True, detections: bool = True) -> Iterator[Segment]:
        """Yields every segment in name order."""
        for name in self.segment_names():
            yield self.read_segment(name, labels=labels, detections=detections)

    def write_segment(self, segment: Segment) -> None:
        """Writes one segment's tables (each atomically)."""
        atomic_write_table(
            poses_to_arrow(segment.name, segment.timestamps_micros, segment.world_from_vehicle),
            self.path(TableKind.POSES, segment.name),
        )
        write_table(self.path(TableKind.DETECTIONS, segment.name), TableKind.DETECTIONS,
                    segment.name, segment.detections)
        if segment.labels is not None:
            write_table(self.path(TableKind.LABELS, segment.name), TableKind.LABELS,
                        segment.name, segment.labels)


def _check_frames(table: BoxTable, frame_ts: np.ndarray, path: Path) -> None:
    bad = ~np.isin(table.timestamps_micros, frame_ts)
    if bad.any():
        raise InputError(f"timestamp {table.timestamps_micros[bad][0]} is not a frame of the "
                         "poses table", path=path, column="timestamp_micros", row=_first_row(bad))


def read_tracks_folder(root: str | Path) -> dict[str, BoxTable]:
    """Reads every ``<segment>.parquet`` of a tracks folder.

    Returns:
        Tracks table per segment name.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("tracks folder not found", path=root)
    return {
        p.stem: read_table(p, TableKind.TRACKS, p.stem)
        for p in sorted(root.glob("*.parquet"))
        if not p.name.startswith(".")
    }
