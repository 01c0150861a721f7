"""Item 3 of issue 15: the demo's report links the HTML replay of one segment."""

from __future__ import annotations

import json
import re

import pytest

from sttrack.cli import main
from sttrack.data.io import DatasetFolder, read_tracks_folder
from sttrack.report.markdown import write_report
from sttrack.view.html import read_replay
from sttrack.view.run import write_views
from tests.report.scenes import paper_results


def test_write_report_links_replays_and_refuses_missing_ones(sim_run, tmp_path):
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-b")
    tracks = {"kf": read_tracks_folder(sim_run["kf"])["seg-b"]}
    write_views(sim_run["data"], {"kf": sim_run["kf"]}, tmp_path / "replay", segments=["seg-b"],
                formats=["html"], cutoffs={"kf": {}})
    results = {"kf": paper_results()["KF"]}
    report = write_report(tmp_path, results, seg, tracks,
                          replays=[("seg-b", "replay/seg-b.html")]).read_text()
    assert "## Replay" in report and "[segment `seg-b`](replay/seg-b.html)" in report
    with pytest.raises(ValueError, match="missing"):
        write_report(tmp_path / "other", results, seg, tracks,
                     replays=[("seg-b", "replay/seg-b.html")])


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_demo_report_links_the_replay_of_its_first_segment(tmp_path, capsys):
    out = tmp_path / "demo"
    main(["demo", "--out", str(out), "--scenes", "1", "--frames", "20", "--workers", "1",
          "--trackers", "kf"])
    capsys.readouterr()
    report = (out / "report" / "report.md").read_text()
    links = re.findall(r"\]\((replay/[^)]+\.html)\)", report)
    assert len(links) == 1
    manifest, _ = read_replay(out / "report" / links[0])
    assert manifest["numFrames"] == 20 and [x["label"] for x in manifest["layers"]][2:] == ["kf"]
    # Its events are at the cutoffs the demo's evaluation reported.
    result = json.loads((out / "eval" / "kf.json").read_text())
    cutoffs = manifest["layers"][2]["cutoffs"]
    for key, metrics in result["classes"].items():
        assert cutoffs[key] == metrics["score_cutoff"]
