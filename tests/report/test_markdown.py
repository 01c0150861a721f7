from __future__ import annotations

import re

import numpy as np

from sttrack.report.markdown import pick_frame, write_report
from sttrack.report.tables import table_i
from tests.report.scenes import moving_segment, paper_results


def test_report_folder_contents(tmp_path):
    seg, tracks = moving_segment(frames=25)
    results = paper_results()
    by_tracker = {"KF": tracks["noisy"], "state-head": tracks["noisy"], "STT": tracks["good"]}
    report = write_report(tmp_path / "rep", results, seg, by_tracker,
                          extra_sections={"How this was made": "`sttrack demo --out rep`"})
    assert report == tmp_path / "rep" / "report.md"
    names = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert names == ["bev_kf.png", "bev_state-head.png", "bev_stt.png", "motp_by_speed.png",
                     "report.md", "state_over_time.png", "table_i.txt", "table_ii.txt"]
    text = report.read_text()
    assert text.startswith("# Stateful tracking report\n")
    assert table_i(results).rstrip() in text
    assert "| STT | Vehicle | 0.049 |" in text
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (tmp_path / "rep" / link).stat().st_size > 1000
    assert len(re.findall(r"!\[", text)) == 5
    assert text.rstrip().endswith("## How this was made\n\n`sttrack demo --out rep`")
    assert "LEVEL_2" in text
    assert (tmp_path / "rep" / "table_i.txt").read_text() == table_i(results, fmt="text")


def test_report_is_deterministic_and_rewrites_in_place(tmp_path):
    seg, tracks = moving_segment(frames=12)
    results = {"KF": paper_results()["KF"]}
    write_report(tmp_path / "a", results, seg, {"KF": tracks["good"]}, frame_index=5)
    write_report(tmp_path / "b", results, seg, {"KF": tracks["good"]}, frame_index=5)
    for p in (tmp_path / "a").iterdir():
        assert p.read_bytes() == (tmp_path / "b" / p.name).read_bytes(), p.name
    write_report(tmp_path / "a", results, seg, {"KF": tracks["good"]}, frame_index=6)
    assert "frame 6" in (tmp_path / "a" / "report.md").read_text()
    assert not [p for p in (tmp_path / "a").iterdir() if p.name.startswith(".")]


def test_pick_frame_skips_the_first_seconds_and_takes_the_busiest():
    seg, _ = moving_segment(frames=40)
    keep = np.flatnonzero((seg.labels.object_ids != "ped") | (seg.labels.timestamps_micros
                                                              == seg.timestamps_micros[33]))
    labels = seg.labels.take(keep)
    seg2 = type(seg)(seg.name, seg.timestamps_micros, seg.world_from_vehicle, seg.detections, labels)
    assert pick_frame(seg2) == 33
    assert pick_frame(seg) == 20  # all frames equal: the first once 2 s of trail exist
