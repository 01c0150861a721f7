"""End to end with the real trackers and evaluator (slow: numba compilation of the evaluator)."""

from __future__ import annotations

import pytest

from sttrack.metrics.evaluate import evaluate
from sttrack.report.markdown import write_report
from sttrack.report.tables import table_i, table_ii
from sttrack.tracking.base import build_tracker, track_segment
from tests.report.scenes import moving_segment


@pytest.mark.slow
def test_report_from_real_trackers_and_eval_json(tmp_path):
    seg, _ = moving_segment(frames=40)
    tracks = {name: track_segment(build_tracker(name), seg)[0] for name in ("kf", "state-head")}
    results = {n: evaluate({seg.name: seg.labels}, {seg.name: t}).to_json() for n, t in tracks.items()}
    text = table_i(results, fmt="text")
    assert text.splitlines()[3].split()[0] == "kf"
    # Perfect detections: every tracker's MOTA is 100 % on both classes.
    assert table_i(results).splitlines()[2].split(" | ")[2] == "100.0"
    assert "Pedestrian" in table_ii(results)
    report = write_report(tmp_path / "rep", results, seg, tracks)
    assert {p.name for p in report.parent.iterdir()} >= {"bev_kf.png", "bev_state-head.png",
                                                          "state_over_time.png", "motp_by_speed.png"}
