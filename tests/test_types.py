from __future__ import annotations

import dataclasses

import pytest

from sttrack.errors import InputError
from sttrack.types import FrozenConfig, ObjectType


@dataclasses.dataclass(frozen=True)
class Inner(FrozenConfig):
    gate_m: float = 2.0
    kind: ObjectType = ObjectType.VEHICLE


@dataclasses.dataclass(frozen=True)
class Outer(FrozenConfig):
    steps: int = 10
    bins: tuple[float, ...] = (0.5, 5.0)
    inner: Inner = Inner()


def test_config_from_toml_with_nested_tuple_enum_and_defaults(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('steps = 3\nbins = [1, 2]\n[inner]\ngate_m = 4\nkind = "pedestrian"\n')
    cfg = Outer.from_toml(path)
    assert cfg == Outer(steps=3, bins=(1.0, 2.0), inner=Inner(gate_m=4.0, kind=ObjectType.PEDESTRIAN))
    assert Outer.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.steps = 4  # type: ignore[misc]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        pytest.param("stepz = 3\n", "unknown key", id="typo in key"),
        pytest.param("steps = [\n", "not valid TOML", id="broken toml"),
        pytest.param("[inner]\ngate = 1\n", "unknown key", id="typo in nested key"),
    ],
)
def test_config_errors_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        Outer.from_toml(path)
    assert "bad.toml" in str(info.value)
