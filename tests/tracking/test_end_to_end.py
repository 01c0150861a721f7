"""End to end on a small simulated split: simulate -> track (kf, state-head) -> eval."""

from __future__ import annotations

import json
import warnings

import pytest

from sttrack.cli import main


def _simulate(root, scenes, frames, seed):
    from sttrack.data.simulate import simulate_dataset

    simulate_dataset(root, scenes=scenes, frames=frames, seed=seed, progress=False)
    return root


def _run(data, tmp_path, tracker):
    out = tmp_path / f"tracks-{tracker}"
    stats = tmp_path / f"stats-{tracker}.json"
    main(["track", "--data", str(data), "--tracker", tracker, "--out", str(out),
          "--stats", str(stats)])
    result = tmp_path / f"eval-{tracker}.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        main(["eval", "--data", str(data), "--tracks", str(out), "--json", str(result)])
    return json.loads(result.read_text()), json.loads(stats.read_text())


def test_small_simulated_split(tmp_path):
    data = _simulate(tmp_path / "sim", scenes=1, frames=40, seed=7)
    kf, kf_stats = _run(data, tmp_path, "kf")
    sh, _ = _run(data, tmp_path, "state-head")
    assert kf_stats["frames"] == 40
    veh = kf["classes"]["vehicle"]
    assert veh["num_objects_gt"] > 100
    assert veh["mota"] > 0.3 and veh["mismatch"] < 0.02
    # same association and life cycle: identical MOTA; only the reported motion differs
    assert sh["classes"]["vehicle"]["mota"] == pytest.approx(veh["mota"])
    assert sh["classes"]["vehicle"]["motp_s"] != veh["motp_s"]


@pytest.mark.slow
def test_simulated_split_kf_near_paper_row(tmp_path):
    data = _simulate(tmp_path / "sim", scenes=4, frames=200, seed=200)
    kf, stats = _run(data, tmp_path, "kf")
    veh = kf["classes"]["vehicle"]
    ped = kf["classes"]["pedestrian"]
    assert stats["frames"] == 800
    assert 0.40 < veh["mota"] < 0.75 and veh["mismatch"] < 0.01
    assert 0.35 < ped["mota"] < 0.80 and ped["mismatch"] < 0.02
