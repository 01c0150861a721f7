"""The KF's documented defaults (docs/tracking.md) are the dataclasses' defaults.

A ``[kf]`` table that leaves a key out gets its default, and ``KalmanConfig()`` is what
``KalmanTracker()`` runs, so the defaults are part of the configuration contract; the table
between the ``kf-defaults`` markers is what users read.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import tomllib

from sttrack.tracking.kalman import ClassParams, KalmanConfig

DOC = Path(__file__).resolve().parents[2] / "docs" / "tracking.md"
CLASSES = ("vehicle", "pedestrian", "cyclist")


def _tables() -> tuple[dict[str, str], dict[str, list[str]]]:
    text = DOC.read_text(encoding="utf-8")
    block = text.split("<!-- kf-defaults:start -->")[1].split("<!-- kf-defaults:end -->")[0]
    top: dict[str, str] = {}
    per_class: dict[str, list[str]] = {}
    for line in block.splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or cells[0] in ("key", "per-class key") or set(cells[0]) <= {"-", ":"}:
            continue
        if len(cells) == 2:
            top[cells[0]] = cells[1]
        else:
            per_class[cells[0]] = cells[1:]
    return top, per_class


def test_the_documented_defaults_are_the_dataclass_defaults() -> None:
    top, per_class = _tables()
    config = KalmanConfig()
    assert set(top) == {"motion_model", "association", "high_score", "low_score", "two_stage"}
    assert config.motion_model.value == top["motion_model"]
    assert config.association.value == top["association"]
    assert config.high_score == float(top["high_score"])
    assert config.low_score == float(top["low_score"])
    assert config.two_stage is tomllib.loads(f"v = {top['two_stage']}")["v"]
    assert set(per_class) == {f.name for f in dataclasses.fields(ClassParams)}
    for key, values in per_class.items():
        for cls, value in zip(CLASSES, values, strict=True):
            assert getattr(getattr(config, cls), key) == float(value), (cls, key)


@pytest.mark.parametrize("cls", CLASSES)
def test_a_key_left_out_of_the_toml_gets_its_default(cls: str) -> None:
    _, per_class = _tables()
    config = KalmanConfig.from_dict({cls: {"q": 0.77}}, where="test")
    params = getattr(config, cls)
    assert params.q == 0.77
    for key, values in per_class.items():
        if key != "q":
            assert getattr(params, key) == float(values[CLASSES.index(cls)]), key
