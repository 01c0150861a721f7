"""The fixed Arrow schemas of DESIGN §3: labels, detections, poses and tracks tables."""

from __future__ import annotations

import enum

import pyarrow as pa

from sttrack.types import BOX_COLUMNS


class TableKind(str, enum.Enum):
    """The four tables of a dataset or tracks folder; the value is the sub-folder name."""

    LABELS = "labels"
    DETECTIONS = "detections"
    POSES = "poses"
    TRACKS = "tracks"


_BOX_FIELDS = [pa.field(c, pa.float64(), nullable=False) for c in BOX_COLUMNS]
_MOTION_FIELDS = [
    pa.field(c, pa.float64(), nullable=True) for c in ("speed_x", "speed_y", "accel_x", "accel_y")
]
_KEY_FIELDS = [
    pa.field("segment", pa.string(), nullable=False),
    pa.field("timestamp_micros", pa.int64(), nullable=False),
]


def features_type(dim: int) -> pa.DataType:
    """Arrow type of the appearance-embedding column for embeddings of size ``dim``."""
    return pa.list_(pa.float32(), dim)


def schema_for(kind: TableKind, feature_dim: int = 0) -> pa.Schema:
    """Returns the exact schema of one table (without simulator ``sim_`` columns).

    Args:
        kind: which table.
        feature_dim: size of the detections' ``features`` embedding (0: no embeddings, the
            column is then a size-0 list, always null).
    """
    if kind is TableKind.LABELS:
        fields = [
            *_KEY_FIELDS,
            pa.field("object_id", pa.string(), nullable=False),
            pa.field("type", pa.int8(), nullable=False),
            *_BOX_FIELDS,
            *_MOTION_FIELDS,
            pa.field("num_lidar_points", pa.int32(), nullable=False),
            pa.field("difficulty", pa.int8(), nullable=False),
        ]
    elif kind is TableKind.DETECTIONS:
        fields = [
            *_KEY_FIELDS,
            pa.field("type", pa.int8(), nullable=False),
            *_BOX_FIELDS,
            pa.field("score", pa.float32(), nullable=False),
            *_MOTION_FIELDS,
            pa.field("features", features_type(feature_dim), nullable=True),
        ]
    elif kind is TableKind.POSES:
        fields = [
            *_KEY_FIELDS,
            pa.field("world_from_vehicle", pa.list_(pa.float64(), 16), nullable=False),
        ]
    elif kind is TableKind.TRACKS:
        fields = [
            *_KEY_FIELDS,
            pa.field("object_id", pa.string(), nullable=False),
            pa.field("type", pa.int8(), nullable=False),
            *_BOX_FIELDS,
            pa.field("score", pa.float32(), nullable=False),
            *_MOTION_FIELDS,
        ]
    else:  # pragma: no cover
        raise ValueError(kind)
    return pa.schema(fields)


SIM_PREFIX = "sim_"
"""Prefix of the simulator's diagnostic columns; nothing outside the simulator may read them."""
