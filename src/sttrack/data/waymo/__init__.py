"""Adapters for real Waymo Open Dataset files (no TensorFlow, no ``waymo_open_dataset``).

- :mod:`~sttrack.data.waymo.v2`: WOD v2 Parquet components ``lidar_box`` and ``vehicle_pose``.
- :mod:`~sttrack.data.waymo.v1`: v1 ``Objects`` protobuf binaries (prediction files, submissions).
- :mod:`~sttrack.data.waymo.proto`: the message classes, built from ``wod_v1.proto``'s numbers.
- :mod:`~sttrack.data.waymo.convert`: whole-folder import and export used by the CLI.
"""

from sttrack.data.waymo.convert import IdentityPosesWarning, ImportSummary, export_waymo, import_waymo
from sttrack.data.waymo.v1 import encode_objects, read_objects, write_objects

__all__ = [
    "IdentityPosesWarning",
    "ImportSummary",
    "encode_objects",
    "export_waymo",
    "import_waymo",
    "read_objects",
    "write_objects",
]
