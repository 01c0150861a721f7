"""Message classes of the Waymo v1 ``Objects`` format, built at import time without protoc.

The messages, field names and numbers are those of ``wod_v1.proto`` next to this module (the
reference text, taken from Waymo's public ``label.proto`` and ``metrics.proto``). They are
declared here once as a table and turned into a ``FileDescriptorProto`` in a private descriptor
pool, so that this module neither needs ``protoc`` nor clashes with the ``waymo_open_dataset``
package if a user has it imported in the same process.

Exports ``Objects``, ``Object``, ``Label``, ``Box`` (``Label.Box``) and ``Metadata``
(``Label.Metadata``).
"""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "waymo.open_dataset"
PROTO_FILE = "sttrack/waymo/wod_v1.proto"

_F = descriptor_pb2.FieldDescriptorProto

# message (dotted name within the package) -> [(field name, number, type, label, type_name)].
# type_name is relative to the package for messages and enums, "" for scalars.
MESSAGES: dict[str, list[tuple[str, int, int, int, str]]] = {
    "Label": [
        ("box", 1, _F.TYPE_MESSAGE, _F.LABEL_OPTIONAL, "Label.Box"),
        ("metadata", 2, _F.TYPE_MESSAGE, _F.LABEL_OPTIONAL, "Label.Metadata"),
        ("type", 3, _F.TYPE_ENUM, _F.LABEL_OPTIONAL, "Label.Type"),
        ("id", 4, _F.TYPE_STRING, _F.LABEL_OPTIONAL, ""),
    ],
    "Label.Box": [
        ("center_x", 1, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("center_y", 2, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("center_z", 3, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("width", 4, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("length", 5, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("height", 6, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("heading", 7, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
    ],
    "Label.Metadata": [
        ("speed_x", 1, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("speed_y", 2, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("accel_x", 3, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
        ("accel_y", 4, _F.TYPE_DOUBLE, _F.LABEL_OPTIONAL, ""),
    ],
    "Object": [
        ("object", 1, _F.TYPE_MESSAGE, _F.LABEL_OPTIONAL, "Label"),
        ("score", 2, _F.TYPE_FLOAT, _F.LABEL_OPTIONAL, ""),
        ("context_name", 4, _F.TYPE_STRING, _F.LABEL_OPTIONAL, ""),
        ("frame_timestamp_micros", 5, _F.TYPE_INT64, _F.LABEL_OPTIONAL, ""),
    ],
    "Objects": [
        ("objects", 1, _F.TYPE_MESSAGE, _F.LABEL_REPEATED, "Object"),
    ],
}

# enum (dotted name within the package) -> [(value name, number)].
ENUMS: dict[str, list[tuple[str, int]]] = {
    "Label.Type": [
        ("TYPE_UNKNOWN", 0),
        ("TYPE_VEHICLE", 1),
        ("TYPE_PEDESTRIAN", 2),
        ("TYPE_SIGN", 3),
        ("TYPE_CYCLIST", 4),
    ],
}


def file_descriptor_proto() -> descriptor_pb2.FileDescriptorProto:
    """The descriptor of ``wod_v1.proto``, built from :data:`MESSAGES` and :data:`ENUMS`."""
    fdp = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto2")
    protos: dict[str, descriptor_pb2.DescriptorProto] = {}
    for name in MESSAGES:  # parents are listed before their nested messages
        parent, _, short = name.rpartition(".")
        container = fdp.message_type if not parent else protos[parent].nested_type
        protos[name] = container.add(name=short)
    for name, fields in MESSAGES.items():
        for field_name, number, ftype, label, type_name in fields:
            f = protos[name].field.add(name=field_name, number=number, type=ftype, label=label)
            if type_name:
                f.type_name = f".{PACKAGE}.{type_name}"
    for name, values in ENUMS.items():
        parent, _, short = name.rpartition(".")
        container = fdp.enum_type if not parent else protos[parent].enum_type
        enum = container.add(name=short)
        for value_name, number in values:
            enum.value.add(name=value_name, number=number)
    return fdp


_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(file_descriptor_proto())


def _message_class(name: str) -> Any:
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}"))


Objects: Any = _message_class("Objects")
Object: Any = _message_class("Object")
Label: Any = _message_class("Label")
Box: Any = _message_class("Label.Box")
Metadata: Any = _message_class("Label.Metadata")
