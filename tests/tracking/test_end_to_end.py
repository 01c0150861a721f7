"""End to end on a small simulated split: simulate -> track (kf, state-head) -> eval."""

from __future__ import annotations

import pytest

from tests import pinned


def _simulate(root, scenes, frames, seed):
    from sttrack.data.simulate import simulate_dataset

    simulate_dataset(root, scenes=scenes, frames=frames, seed=seed, progress=False)
    return root


def _run(data, tmp_path, tracker):
    return pinned.track_and_eval(data, tmp_path, tracker)


def test_small_simulated_split(tmp_path):
    # The same seeded run as `python -m tests.pinned` pins: the figures are deterministic, so they
    # are compared exactly (a band such as MOTA > 0.3 let a broken filter through).
    kf, kf_stats = pinned.run_cli_split(tmp_path, "kf")
    sh, sh_stats = pinned.run_cli_split(tmp_path, "state-head")
    assert kf_stats["frames"] == sh_stats["frames"] == pinned.E2E_SPLIT["frames"]
    assert 0 < kf_stats["step_ms_p50"] <= kf_stats["step_ms_p99"]
    pins = pinned.load_pins()["end_to_end"]
    assert pins["split"] == pinned.E2E_SPLIT
    for name, result in (("kf", kf), ("state-head", sh)):
        moved = pinned.differences(pinned.figures_of(result), pins["trackers"][name])
        assert not moved, f"{name}: " + "; ".join(moved)
    # same association and life cycle: identical MOTA and counts; only the reported motion differs
    for cls, veh in kf["classes"].items():
        other = sh["classes"][cls]
        for key in ("num_objects_gt", "mota", "fp", "miss", "mismatch", "motp"):
            assert other[key] == veh[key], (cls, key)
        assert other["motp_s"]["velocity"] != veh["motp_s"]["velocity"]


@pytest.mark.slow
def test_simulated_split_kf_near_paper_row(tmp_path):
    data = _simulate(tmp_path / "sim", scenes=4, frames=200, seed=200)
    kf, stats = _run(data, tmp_path, "kf")
    veh = kf["classes"]["vehicle"]
    ped = kf["classes"]["pedestrian"]
    assert stats["frames"] == 800
    assert 0.40 < veh["mota"] < 0.75 and veh["mismatch"] < 0.01
    assert 0.35 < ped["mota"] < 0.80 and ped["mismatch"] < 0.02
