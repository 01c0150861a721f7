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


@pytest.mark.parametrize("tracker", pinned.PINNED_RUNS)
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


def test_perturbed_tracks_switch_ids_and_sit_on_cutoffs():
    import numpy as np

    from sttrack.data.io import BoxTable
    from sttrack.data.schema import TableKind

    frames, per = 12, 3
    ts = np.repeat(np.arange(frames) * 100_000, per + 1)
    types = np.tile([1] * per + [2], frames).astype(np.int8)
    ids = np.tile(["a", "b", "c", "p"], frames)
    tracks = BoxTable.from_columns(TableKind.TRACKS, ts, np.zeros((len(ts), 7)), types,
                                   object_ids=ids, scores=np.full(len(ts), 0.7349, np.float32))
    out = pinned.perturbed_tracks(tracks)
    assert out.scores.dtype == np.float32 and (out.scores == np.float32(0.73)).all()
    got = out.object_ids.reshape(frames, per + 1)
    for f in range(frames):
        want = ["c", "a", "b", "p"] if (f // 5) % 2 else ["a", "b", "c", "p"]
        assert got[f].tolist() == want, f  # rotated within a class, so unique per frame and class
