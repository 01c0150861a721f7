"""Every tracker's accuracy on a small seeded split, pinned to its deterministic value.

A wide band (``MOTA > 0.3``) lets through the bugs that matter: a Kalman filter with the wrong
noise model or a random-weights STT checkpoint still lands in any band. The split is simulated,
tracked and evaluated here; the pins live in ``tests/pinned_accuracy.json``. When a deliberate
change moves them (the world, a tracker's configuration, the shipped checkpoint), re-pin with
``.venv/bin/python -m tests.pinned --write`` and name that change in the commit (docs/testing.md).
"""

from __future__ import annotations

import pytest

from tests import pinned


@pytest.fixture(scope="module")
def computed(tmp_path_factory):
    return pinned.compute(tmp_path_factory.mktemp("pinned"))


def test_split_is_the_pinned_one():
    assert pinned.load_pins()["split"] == pinned.SPLIT


@pytest.mark.parametrize("tracker", pinned.TRACKERS)
def test_accuracy_is_pinned(computed, tracker):
    want = pinned.load_pins()["trackers"][tracker]
    got = computed["trackers"][tracker]
    assert set(want) == {"vehicle", "pedestrian", "cyclist"}  # every class is pinned
    moved = pinned.differences(got, want)
    assert not moved, (f"{tracker}: pinned accuracy moved (re-pin only for an intended change, "
                       "naming it in the commit: python -m tests.pinned --write):\n  "
                       + "\n  ".join(moved))


@pytest.mark.parametrize(
    ("got", "moved"),
    [
        ({}, ["vehicle: present in pins only"]),
        ({"vehicle": {"mota": 0.5 + 1e-6}}, ["vehicle.mota: pinned 0.5, got 0.500001"]),
        ({"vehicle": {"mota": 0.5 + 1e-12}}, []),
    ],
    ids=["class lost", "figure moved", "float noise"],
)
def test_differences_reports_each_moved_figure(got, moved, monkeypatch):
    monkeypatch.setattr(pinned, "FIGURES", ("mota",))
    assert pinned.differences(got, {"vehicle": {"mota": 0.5}}) == moved
