"""Array aliases, enums and the frozen-config base shared by the whole package.

Conventions (as in the Waymo Open Dataset, DESIGN §3): boxes are ``(N, 7)`` arrays of
``center_x, center_y, center_z, length, width, height, heading`` in metres and radians, in the
vehicle frame of their timestamp; speeds and accelerations are ``(N, 2)`` ground-relative vectors
expressed along the vehicle-frame axes of that timestamp.
"""

from __future__ import annotations

import dataclasses
import enum
import sys
import types as _pytypes
import typing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

from sttrack.errors import InputError

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
StrArray = npt.NDArray[np.object_]

BOX_COLUMNS: tuple[str, ...] = (
    "center_x",
    "center_y",
    "center_z",
    "length",
    "width",
    "height",
    "heading",
)
"""The 7 box columns, in the order of the ``(N, 7)`` box arrays."""

# Indices into a (N, 7) box array.
X, Y, Z, LENGTH, WIDTH, HEIGHT, HEADING = range(7)


class ObjectType(enum.IntEnum):
    """Waymo object type enum (``label.proto``)."""

    UNKNOWN = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    SIGN = 3
    CYCLIST = 4

    @property
    def key(self) -> str:
        """Lower-case name used as a JSON / TOML key (``vehicle``)."""
        return self.name.lower()


TRACKED_TYPES: tuple[ObjectType, ...] = (
    ObjectType.VEHICLE,
    ObjectType.PEDESTRIAN,
    ObjectType.CYCLIST,
)
"""The classes that are tracked and evaluated."""


class Difficulty(enum.IntEnum):
    """Waymo difficulty level of a ground-truth box."""

    UNSET = 0
    LEVEL_1 = 1
    LEVEL_2 = 2


C = TypeVar("C", bound="FrozenConfig")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Reads a TOML file; a missing or malformed file is an :class:`InputError` naming it."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError("config file not found", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path=path) from None


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Converts a TOML value to the dataclass field's annotated type (tuples, enums, nested)."""
    origin = typing.get_origin(annotation)
    if dataclasses.is_dataclass(annotation) and isinstance(value, dict):
        return annotation.from_dict(value, where=where)  # type: ignore[union-attr]
    if origin in (typing.Union, _pytypes.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0], where) if len(args) == 1 else value
    if origin is tuple and isinstance(value, list):
        items = typing.get_args(annotation)
        if len(items) == 2 and items[1] is Ellipsis:
            return tuple(_coerce(v, items[0], where) for v in value)
        return tuple(_coerce(v, a, where) for v, a in zip(value, items, strict=False))
    if origin is dict and isinstance(value, dict):
        _, vt = typing.get_args(annotation)
        return {k: _coerce(v, vt, f"{where}.{k}") for k, v in value.items()}
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return annotation[value.upper()] if isinstance(value, str) else annotation(value)
    return value


@dataclasses.dataclass(frozen=True)
class FrozenConfig:
    """Base of every configuration: frozen, comparable, loadable from TOML and dict.

    Unknown keys are an error (a typo in a config file must not be silently ignored).
    """

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any], where: str = "config") -> C:
        """Builds the config from a (possibly nested) dict, with defaults for missing keys.

        Args:
            data: keys are field names.
            where: names the source in error messages.

        Returns:
            The config.
        """
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(fields))
        if unknown:
            raise InputError(
                f"unknown key(s) {', '.join(unknown)} for {cls.__name__}; "
                f"known: {', '.join(sorted(fields))}",
                path=where,
            )
        kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            raise InputError(f"invalid {cls.__name__}: {exc}", path=where) from None

    @classmethod
    def from_toml(cls: type[C], path: str | Path, section: str | None = None) -> C:
        """Loads the config from a TOML file, optionally from one ``[section]`` of it."""
        data = load_toml(path)
        if section is not None:
            data = data.get(section, {})
        return cls.from_dict(data, where=str(path))

    def to_dict(self) -> dict[str, Any]:
        """Returns the config as plain Python values (enums by name), e.g. to save it."""

        def plain(v: Any) -> Any:
            if isinstance(v, enum.Enum):
                return v.name.lower()
            if dataclasses.is_dataclass(v) and not isinstance(v, type):
                return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return v

        return plain(self)  # type: ignore[no-any-return]

    def replace(self: C, **changes: Any) -> C:
        """Returns a copy with some fields changed."""
        return dataclasses.replace(self, **changes)
