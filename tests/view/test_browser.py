"""The replay page in headless Chromium: it steps frames, toggles layers and draws what it should.

Needs Debian's chromium: ``make browser-deps`` (root; apt-get install chromium). Marked slow (run
with ``pytest -m slow tests/view``) and skipped with that hint when ``/usr/bin/chromium`` is absent.
The page's test hook (``?test=action,...``) drives its real UI — keydown events on the document,
clicks on the layer check boxes, mouse events on the canvas — and reports the frame, the boxes
drawn per layer, canvas pixels and the tooltip / side-panel text.
"""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.io import DatasetFolder, read_tracks_folder
from sttrack.view.events import GT_MISS, PR_MATCHED, segment_events
from sttrack.view.run import best_cutoffs, write_views
from tests.view import chromium

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not chromium.available(),
                       reason="needs Debian's headless chromium: run `make browser-deps` (root)"),
    pytest.mark.filterwarnings("ignore:.*repeat an object_id"),
]
BACKGROUND = np.array([21, 23, 28])  # the page's canvas background, #15171c


def _world_xy(seg, table, rows):
    f = np.searchsorted(seg.timestamps_micros, table.timestamps_micros[rows])
    pose = seg.world_from_vehicle[f]
    return np.einsum("rij,rj->ri", pose[:, :2, :3], table.boxes[rows, :3]) + pose[:, :2, 3]


def _isolated_near_ego(seg, table, rows, frame, others):
    """The row of ``rows`` closest to the ego whose centre is > 7 m from every other box."""
    xy = _world_xy(seg, table, rows)
    ego = seg.world_from_vehicle[frame, :2, 3]
    other_xy = np.concatenate([_world_xy(seg, t, r) for t, r in others])
    best, best_d = None, np.inf
    for r, p in zip(rows, xy, strict=True):
        d_other = np.hypot(*(other_xy - p).T)
        d_other = d_other[d_other > 1e-6]
        d_ego = float(np.hypot(*(p - ego)))
        if 8.0 < d_ego < 40.0 and d_other.min() > 7.0 and d_ego < best_d:
            best, best_d = int(r), d_ego
    assert best is not None
    return best


def test_page_steps_frames_toggles_layers_and_draws(sim_run, tmp_path):
    write_views(sim_run["data"], {"kf": sim_run["kf"], "sh": sim_run["sh"]}, tmp_path,
                segments=["seg-a"], formats=["html"])
    page = tmp_path / "seg-a.html"
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-a")
    kf = read_tracks_folder(sim_run["kf"])["seg-a"]
    sh = read_tracks_folder(sim_run["sh"])["seg-a"]
    ev = segment_events(seg.labels, kf, seg.timestamps_micros,
                        best_cutoffs(sim_run["data"], {"kf": sim_run["kf"]})["kf"])
    ts7 = seg.timestamps_micros[7]
    lab7 = np.flatnonzero(seg.labels.timestamps_micros == ts7)
    kf7 = np.flatnonzero(kf.timestamps_micros == ts7)
    # Probed alone (the other layers hidden): far from the other boxes of its own layer.
    missed = lab7[ev.gt_status[lab7] == GT_MISS]
    gt_row = _isolated_near_ego(seg, seg.labels, missed, 7, [(seg.labels, lab7)])
    matched = kf7[ev.track_status[kf7] == PR_MATCHED]
    kf_row = _isolated_near_ego(seg, kf, matched, 7, [(kf, kf7)])
    actions = ["frame:5", "key:ArrowRight", "key:ArrowRight", "key:ArrowRight:shift",
               "key:ArrowLeft:shift", "key:End", "key:Home", "frame:7", "toggle:gt", "toggle:gt",
               "toggle:det", "toggle:trk0", "toggle:trk1", "toggle:ego", "toggle:arrows",
               f"probe:gt:{gt_row}", f"hover:gt:{gt_row}", "toggle:gt", f"probe:gt:{gt_row}",
               "toggle:trk0", f"probe:trk0:{kf_row}", f"click:trk0:{kf_row}"]
    report = chromium.run_test_hook(page, actions)
    steps = report["steps"]
    assert [s["action"] for s in steps] == actions
    assert [s["frame"] for s in steps[:8]] == [5, 6, 7, 17, 7, 39, 0, 7]
    assert all(s["slider"] == s["frame"] for s in steps)

    def expected(frame, gt=True, det=True, trk0=True, trk1=True, ego=True):
        ts = seg.timestamps_micros[frame]
        count = {"gt": int((seg.labels.timestamps_micros == ts).sum()),
                 "det": int((seg.detections.timestamps_micros == ts).sum()),
                 "trk0": int((kf.timestamps_micros == ts).sum()),
                 "trk1": int((sh.timestamps_micros == ts).sum()), "ego": 1}
        on = {"gt": gt, "det": det, "trk0": trk0, "trk1": trk1, "ego": ego}
        return {k: v if on[k] else 0 for k, v in count.items()}

    for s in steps[:8]:
        assert s["drawn"] == expected(s["frame"]), s["action"]
    assert steps[8]["drawn"] == expected(7, gt=False)
    assert steps[9]["drawn"] == expected(7)
    only_gt = expected(7, det=False, trk0=False, trk1=False, ego=False)
    assert steps[15]["drawn"] == only_gt
    # The missed gt is drawn in the miss colour (magenta) where it lies; hidden, the canvas is empty.
    r, g, b, _ = steps[15]["pixel"]
    assert r - g > 30 and b - g > 30, steps[15]["pixel"]
    assert np.abs(np.array(steps[18]["pixel"][:3]) - BACKGROUND).max() <= 15, steps[18]["pixel"]
    gt_id = seg.labels.object_ids[gt_row]
    assert f"id {gt_id}" in steps[16]["tooltip"] and "kf: MISSED" in steps[16]["tooltip"]
    # The track is drawn (not background) and clicking it selects it: panel and its time series.
    assert np.abs(np.array(steps[20]["pixel"][:3]) - BACKGROUND).max() > 40, steps[20]["pixel"]
    info = steps[21]["info"]
    track_id = kf.object_ids[kf_row]
    assert info.startswith("tracks: kf\n") and f"id {track_id}\n" in info
    assert f"matched gt {seg.labels.object_ids[ev.track_gt[kf_row]]}:" in info
    frames_with_id = len(np.unique(kf.timestamps_micros[kf.object_ids == track_id]))
    assert steps[21]["chartPoints"] == frames_with_id
