"""Data: the Parquet dataset and tracks folders (DESIGN §3), the simulator and the Waymo adapters."""

from sttrack.data.io import (
    BoxTable,
    DatasetFolder,
    Frame,
    Segment,
    read_table,
    read_tracks_folder,
    write_table,
)
from sttrack.data.schema import TableKind

__all__ = [
    "BoxTable",
    "DatasetFolder",
    "Frame",
    "Segment",
    "TableKind",
    "read_table",
    "read_tracks_folder",
    "write_table",
]
