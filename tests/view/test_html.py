"""The HTML replay: its embedded data checked against the input tables, self-containment, bytes."""

from __future__ import annotations

import re

import numpy as np
import pytest

from sttrack.data.io import DatasetFolder, read_tracks_folder
from sttrack.metrics import evaluate_folder
from sttrack.metrics.config import CLASS_KEYS
from sttrack.view.events import segment_events
from sttrack.view.html import SWITCH_BIT, read_replay
from sttrack.view.run import write_views

FRAMES = (5, 35)


@pytest.fixture(scope="module")
def replay(sim_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    write_views(sim_run["data"], {"kf": sim_run["kf"], "sh": sim_run["sh"]}, out,
                segments=["seg-a"], frames=FRAMES, formats=["html"])
    return out / "seg-a.html"


def _world(poses, frame_of_row, boxes, speed):
    """Independent world-frame BEV of rows: full 4x4 pose on the centre, yaw from the matrix."""
    pose = poses[frame_of_row]
    centre = np.einsum("rij,rj->ri", pose, np.column_stack([boxes[:, :3], np.ones(len(boxes))]))
    yaw_ego = np.arctan2(pose[:, 1, 0], pose[:, 0, 0])
    c, s = np.cos(yaw_ego), np.sin(yaw_ego)
    v = np.column_stack([c * speed[:, 0] - s * speed[:, 1], s * speed[:, 0] + c * speed[:, 1]])
    return centre[:, :2], boxes[:, 6] + yaw_ego, v


def _angle_diff(a, b):
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def test_embedded_layers_match_the_input_tables(sim_run, replay):
    manifest, arrays = read_replay(replay)
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-a")
    tracks = {k: read_tracks_folder(sim_run[k])["seg-a"] for k in ("kf", "sh")}
    assert manifest["segment"] == "seg-a" and manifest["firstFrame"] == 5
    assert manifest["numFrames"] == 30
    assert [layer["key"] for layer in manifest["layers"]] == ["gt", "det", "trk0", "trk1"]
    assert [layer["label"] for layer in manifest["layers"][2:]] == ["kf", "sh"]
    shown_ts = seg.timestamps_micros[5:35]
    assert np.array_equal(arrays["frame.t"], shown_ts - shown_ts[0])
    cm, yaw_scale, null = (manifest["scales"][k] for k in ("cm", "yaw", "nullI16"))
    origin = np.array(manifest["originM"])
    ego = seg.world_from_vehicle[5:35, :2, 3]
    assert np.abs(np.column_stack([arrays["ego.x"], arrays["ego.y"]]) / cm + origin - ego).max() < 0.006
    tables = {"gt": seg.labels, "det": seg.detections, "trk0": tracks["kf"], "trk1": tracks["sh"]}
    for key, table in tables.items():
        keep = np.isin(table.timestamps_micros, shown_ts)
        t = table.take(keep)
        frame_of_row = np.searchsorted(seg.timestamps_micros, t.timestamps_micros)
        xy, yaw, v = _world(seg.world_from_vehicle, frame_of_row, t.boxes, t.speed)
        _, _, acc = _world(seg.world_from_vehicle, frame_of_row, t.boxes, t.accel)
        got_xy = np.column_stack([arrays[f"{key}.x"], arrays[f"{key}.y"]]) / cm + origin
        assert len(got_xy) == len(t) > 0, key
        counts = np.bincount(frame_of_row - 5, minlength=30)
        assert np.array_equal(np.diff(arrays[f"{key}.off"]), counts), key
        assert np.abs(got_xy - xy).max() < 0.006, key
        assert _angle_diff(arrays[f"{key}.yaw"] / yaw_scale, yaw).max() < 1e-4, key
        assert np.abs(arrays[f"{key}.l"] / cm - t.boxes[:, 3]).max() < 0.006, key
        assert np.abs(arrays[f"{key}.w"] / cm - t.boxes[:, 4]).max() < 0.006, key
        assert np.array_equal(arrays[f"{key}.type"], t.types), key
        vx = arrays[f"{key}.vx"]
        assert np.array_equal(vx == null, np.isnan(t.speed[:, 0])), key
        ok = vx != null
        assert np.abs(vx[ok] / cm - v[ok, 0]).max() < 0.006, key
        assert np.abs(arrays[f"{key}.vy"][ok] / cm - v[ok, 1]).max() < 0.006, key
        for j, axis in enumerate(("ax", "ay")):
            got = arrays[f"{key}.{axis}"]
            assert np.array_equal(got == null, np.isnan(t.accel[:, j])), key
            ok = got != null
            assert np.abs(got[ok] / cm - acc[ok, j]).max() < 0.006, key
        if t.scores is not None:
            assert np.abs(arrays[f"{key}.score"] / 255 - t.scores).max() <= 0.5 / 255 + 1e-6
        if t.object_ids is not None:
            ids = manifest["layers"][list(tables).index(key)]["ids"]
            assert [ids[i] for i in arrays[f"{key}.id"]] == list(t.object_ids), key


@pytest.mark.filterwarnings("ignore:.*repeat an object_id")
def test_embedded_events_are_the_evaluation_at_its_best_cutoffs(sim_run, replay):
    manifest, arrays = read_replay(replay)
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-a")
    shown = np.isin(seg.labels.timestamps_micros, seg.timestamps_micros[5:35])
    g0 = int(np.flatnonzero(shown)[0])
    for k, name in enumerate(("kf", "sh")):
        layer = manifest["layers"][2 + k]
        best = evaluate_folder(sim_run["data"], sim_run[name], progress=False).best_cutoffs()
        assert layer["cutoffs"] == dict(zip(CLASS_KEYS, best, strict=True))
        trk = read_tracks_folder(sim_run[name])["seg-a"]
        ev = segment_events(seg.labels, trk, seg.timestamps_micros, layer["cutoffs"])
        rows = np.isin(trk.timestamps_micros, seg.timestamps_micros[5:35])
        status = arrays[f"trk{k}.status"]
        assert np.array_equal(status & 3, ev.track_status[rows])
        assert np.array_equal((status & SWITCH_BIT) > 0, ev.mismatches[rows] > 0)
        assert (status & SWITCH_BIT).any() and (status & 3 == 2).any()
        match = arrays[f"trk{k}.match"]
        assert np.array_equal(match, np.where(ev.track_gt[rows] >= 0, ev.track_gt[rows] - g0, -1))
        assert np.array_equal(arrays[f"trk{k}.gtStatus"], ev.gt_status[shown])
        assert layer["counts"]["mismatch"] == int(ev.mismatches[rows].sum())


def test_page_is_self_contained(replay):
    text = replay.read_text()
    page = re.sub(r'(<script type="application/octet-stream" id="sttrack-data">).*?(</script>)',
                  r"\1\2", text, flags=re.S)
    assert len(page) < 60_000  # everything else is the embedded data
    for needle in ("http:", "https:", "//cdn", "<link", "src=", "href=", "fetch(", "import(",
                   "XMLHttpRequest"):
        assert needle not in page, needle
    assert page.count("<script") == 3  # manifest, data, the app


def test_same_inputs_same_bytes(sim_run, tmp_path, replay):
    write_views(sim_run["data"], {"kf": sim_run["kf"], "sh": sim_run["sh"]}, tmp_path,
                segments=["seg-a"], frames=FRAMES)
    assert (tmp_path / "seg-a.html").read_bytes() == replay.read_bytes()
    again = tmp_path / "again"
    write_views(sim_run["data"], {"kf": sim_run["kf"], "sh": sim_run["sh"]}, again,
                segments=["seg-a"], frames=FRAMES, formats=["mcap"])
    assert (again / "seg-a.mcap").read_bytes() == (tmp_path / "seg-a.mcap").read_bytes()


def test_read_replay_rejects_other_files(tmp_path):
    other = tmp_path / "x.html"
    other.write_text("<html></html>")
    with pytest.raises(ValueError, match="not an sttrack replay"):
        read_replay(other)


def test_names_cannot_break_out_of_the_page(sim_run, tmp_path):
    name = "kf</script><!--<script>"
    write_views(sim_run["data"], {name: sim_run["kf"]}, tmp_path, segments=["seg-b"],
                frames=(0, 2), formats=["html"], cutoffs={name: {}})
    text = (tmp_path / "seg-b.html").read_text()
    assert text.count("</script>") == 3 and "<!--" not in text
    manifest, _ = read_replay(tmp_path / "seg-b.html")
    assert manifest["layers"][-1]["label"] == name
