from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sttrack.data.io import BoxTable, Segment
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.report import plots
from tests.conftest import tiny_segment
from tests.report.scenes import moving_segment, paper_results

PNG = b"\x89PNG\r\n\x1a\n"


def _tracks_from_labels(segment: Segment) -> BoxTable:
    lab = segment.labels
    return BoxTable.from_columns(TableKind.TRACKS, lab.timestamps_micros, lab.boxes + 0.1, lab.types,
                                 object_ids=[f"t{i}" for i in lab.object_ids],
                                 scores=np.full(len(lab), 0.7), speed=lab.speed, accel=lab.accel)


def test_box_corners_of_a_rotated_box():
    corners = plots.box_corners(np.array([[1.0, 2.0, 0.0, 4.0, 2.0, 1.5, np.pi / 2]]))
    np.testing.assert_allclose(corners[0], [[0.0, 4.0], [0.0, 0.0], [2.0, 0.0], [2.0, 4.0]],
                               atol=1e-12)


@pytest.mark.parametrize(
    ("track_xy", "track_type", "expected"),
    [
        pytest.param([[10.5, 0.0]], 1, [0], id="within the vehicle gate"),
        pytest.param([[12.5, 0.0]], 1, [-1], id="beyond the vehicle gate"),
        pytest.param([[10.5, 0.0]], 2, [-1], id="other type never matches"),
        pytest.param([[11.9, 0.0], [10.2, 0.0]], 1, [1], id="nearest of two"),
        pytest.param(np.zeros((0, 2)), 1, [-1], id="no tracks"),
    ],
)
def test_gated_nearest_match(track_xy, track_type, expected):
    gt = BoxTable.from_columns(TableKind.LABELS, [0], [[10.0, 0.0, 0, 4, 2, 1.5, 0]], [1],
                               object_ids=["a"])
    n = len(track_xy)
    boxes = np.column_stack([np.asarray(track_xy).reshape(n, 2), np.tile([0, 4, 2, 1.5, 0], (n, 1))])
    tracks = BoxTable.from_columns(TableKind.TRACKS, [0] * n, boxes, [track_type] * n,
                                   object_ids=[str(i) for i in range(n)])
    assert plots.match_tracks_to_gt(gt, tracks).tolist() == expected


def test_select_objects_prefers_moving_well_tracked_objects():
    seg, tracks = moving_segment(frames=12)
    assert plots.select_objects(seg, tracks, num_objects=2) == ["car", "ped"]
    # A tracker that never follows the car pushes it behind the pedestrian.
    lost = tracks["good"].take(np.flatnonzero(tracks["good"].object_ids != "t-car"))
    assert plots.select_objects(seg, {"lost": lost}, num_objects=3) == ["ped", "car", "parked"]


def test_bev_scene_png_is_written_and_deterministic(tmp_path):
    seg, tracks = moving_segment(frames=25)
    a = plots.plot_bev_scene(seg, tracks["noisy"], 24, tmp_path / "a.png", tracker_name="noisy")
    b = plots.plot_bev_scene(seg, tracks["noisy"], 24, tmp_path / "b.png", tracker_name="noisy")
    data = a.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000
    assert data == b.read_bytes()
    # Another frame is another picture.
    plots.plot_bev_scene(seg, tracks["noisy"], 3, tmp_path / "c.png")
    assert (tmp_path / "c.png").read_bytes() != data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png", "c.png"]  # no temp files


def test_bev_scene_of_the_tiny_segment_and_of_an_empty_frame(tmp_path):
    seg = tiny_segment()
    out = plots.plot_bev_scene(seg, _tracks_from_labels(seg), 1, tmp_path / "tiny.png")
    assert out.read_bytes().startswith(PNG)
    empty = plots.plot_bev_scene(Segment(seg.name, seg.timestamps_micros, seg.world_from_vehicle,
                                         BoxTable.empty(TableKind.DETECTIONS)),
                                 BoxTable.empty(TableKind.TRACKS), 0, tmp_path / "empty.png")
    assert empty.read_bytes().startswith(PNG)
    with pytest.raises(InputError, match="out of range"):
        plots.plot_bev_scene(seg, _tracks_from_labels(seg), 3, tmp_path / "x.png")


def test_state_over_time_png(tmp_path):
    seg, tracks = moving_segment(frames=20)
    out = plots.plot_state_over_time(seg, tracks, tmp_path / "state.png", num_objects=2)
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000
    assert plots.plot_state_over_time(seg, tracks, tmp_path / "again.png",
                                      num_objects=2).read_bytes() == data
    tiny = tiny_segment()
    assert plots.plot_state_over_time(tiny, {"kf": _tracks_from_labels(tiny)},
                                      tmp_path / "tiny.png").read_bytes().startswith(PNG)
    unlabeled = Segment(tiny.name, tiny.timestamps_micros, tiny.world_from_vehicle, tiny.detections)
    with pytest.raises(InputError, match="no ground truth"):
        plots.plot_state_over_time(unlabeled, {"kf": _tracks_from_labels(tiny)}, tmp_path / "n.png")
    with pytest.raises(InputError, match="not in the labels"):
        plots.plot_state_over_time(seg, tracks, tmp_path / "n.png", object_ids=["nobody"])


def test_motp_by_speed_png(tmp_path):
    out = plots.plot_motp_by_speed(paper_results(), tmp_path / "motp.png",
                                   speed_bins_mps={"vehicle": (0.5, 5.0), "pedestrian": (0.2, 1.5)})
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000
    single = plots.plot_motp_by_speed({"KF": paper_results()["KF"]}, tmp_path / "one.png",
                                      states=("velocity",))
    assert single.read_bytes() != data
    with pytest.raises(InputError, match="no class"):
        plots.plot_motp_by_speed({"KF": {"level": 2, "classes": {}}}, tmp_path / "none.png")


def test_id_colours_are_stable():
    # "Stable" means across runs: each process salts str hashes differently (PYTHONHASHSEED),
    # so a colour from hash(id) would agree within one process and differ between two.
    ids = [f"track-{i}" for i in range(40)] + ["0", "a", "sim-s42-0000/17"]
    code = ("import json, sys; from sttrack.report.plots import id_color; "
            "print(json.dumps([id_color(i) for i in json.loads(sys.argv[1])]))")
    runs = [json.loads(subprocess.run([sys.executable, "-c", code, json.dumps(ids)], check=True,
                                      capture_output=True, text=True,
                                      env={**os.environ, "PYTHONHASHSEED": seed}).stdout)
            for seed in ("1", "2")]
    here = [list(plots.id_color(i)) for i in ids]
    assert runs[0] == runs[1] == here
    assert len({tuple(c) for c in here}) > 10  # and they do differ between ids
    colors = {plots.id_color(str(i)) for i in range(200)}
    assert len(colors) == 18 and not any(c[0] == c[1] == c[2] for c in colors)  # no greys
