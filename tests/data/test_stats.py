"""sttrack.data.stats and the ``stats`` command, on hand-made data with known answers."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.data.schema import TableKind
from sttrack.data.stats import compute_stats, format_stats, stats_of_segments
from sttrack.geometry.transforms import make_pose, wrap_angle
from tests.conftest import tiny_segment


def test_tiny_dataset_known_numbers(tiny_dataset):
    # two segments (3 + 4 frames), each frame: a static car (100 points) and a static pedestrian
    # (3 points: LEVEL_2), detected by boxes offset by 0.05 in every column
    out = compute_stats(tiny_dataset)
    assert out["segments"] == 2 and out["frames"] == 7
    assert out["detections_per_frame"] == pytest.approx(2.0)
    car = out["classes"]["vehicle"]
    ped = out["classes"]["pedestrian"]
    assert "cyclist" not in out["classes"]
    assert car["gt"]["boxes_per_frame"] == pytest.approx(1.0)
    assert car["gt"]["static_fraction"] == 1.0
    assert car["gt"]["level2_fraction"] == 0.0
    assert ped["gt"]["level2_fraction"] == 1.0
    assert car["detector"]["recall_level1"] == 1.0
    assert math.isnan(ped["detector"]["recall_level1"])  # no LEVEL_1 pedestrian
    assert ped["detector"]["recall_level2"] == 1.0
    assert car["detector"]["recall_by_range"]["0-30m"]["all"] == 1.0
    assert car["detector"]["recall_by_range"]["30-50m"]["num_gt"] == 0
    assert car["detector"]["fp_per_frame"]["score>=0.5"] == 0.0
    assert out["overall"]["false_fraction_score_0.5"] == 0.0
    # centre offset (0.05, 0.05) -> error 0.0707 m for every pair (IoU pairing, no sim ids)
    assert car["detector"]["center_error_m"]["mean"] == pytest.approx(0.05 * math.sqrt(2))
    assert car["detector"]["heading_flip_rate"] == 0.0
    assert car["gt"]["fd_speed_error_median_mps"] == pytest.approx(10.0)  # ego moves, labels say 0
    table = car["detector"]["score_vs_iou"]
    assert sum(r["count"] for r in table) == 7
    assert table[-1]["count"] == 7 and table[-1]["true_fraction"] == 1.0
    text = format_stats(out)
    assert "recall LEVEL_1" in text and "vehicle" in text


def test_false_positive_and_miss_counts():
    seg = tiny_segment("s", frames=2)
    det = seg.detections
    # frame 0: move the car detection 3 m away (a FP and a miss); add a clutter box at 60 m
    boxes = det.boxes.copy()
    boxes[0, 0] += 3.0
    extra = np.array([[60.0, 0.0, 1.0, 4.0, 2.0, 1.5, 0.0]])
    new = BoxTable.from_columns(
        TableKind.DETECTIONS, np.concatenate([det.timestamps_micros, det.timestamps_micros[:1]]),
        np.concatenate([boxes, extra]), np.concatenate([det.types, [1]]),
        scores=np.concatenate([det.scores, [0.4]]), features=np.concatenate(
            [det.features, np.zeros((1, det.features.shape[1]), np.float32)]))
    out = stats_of_segments([dataclasses.replace(seg, detections=new)])
    car = out["classes"]["vehicle"]["detector"]
    assert car["recall_level2"] == pytest.approx(0.5)
    assert car["fp_per_frame"]["score>=0"] == pytest.approx(1.0)  # 2 FPs over 2 frames
    assert car["fp_per_frame"]["score>=0.5"] == pytest.approx(0.5)
    assert car["false_fraction_score_0.5"] == pytest.approx(0.5)


def test_motion_consistency_detects_wrong_speed_labels():
    seg = tiny_segment("s", frames=5)
    # the ego moves 1 m per frame along x in the world and the objects are static in the
    # vehicle frame: they move at 10 m/s in the world, but the labels say 0
    out = stats_of_segments([seg])
    assert out["classes"]["vehicle"]["gt"]["fd_speed_error_median_mps"] == pytest.approx(10.0)


def test_cli_prints_tables_and_writes_json(tiny_dataset, tmp_path, capsys):
    path = tmp_path / "s.json"
    main(["stats", "--data", str(tiny_dataset), "--json", str(path), "--quiet"])
    printed = capsys.readouterr().out
    assert "ground truth" in printed and "score vs IoU" in printed
    data = json.loads(path.read_text())
    assert data["classes"]["vehicle"]["detector"]["recall_level1"] == 1.0
    # issue 11's statistics, in the JSON and the tables
    assert data["overall"]["ego_yaw_change_30deg_fraction"] == 0.0
    assert data["classes"]["vehicle"]["gt"]["heading_off_axis_10deg_fraction"] == 0.0  # 0.1 rad
    assert "ego yaw change >= 30 deg" in printed and "turning >=0.15 rad/s" in printed
    assert "label speed err vs truth" in printed and "1 s fd speed err median" in printed


@pytest.mark.parametrize("make", [
    pytest.param(lambda p: p / "missing", id="missing folder"),
    pytest.param(lambda p: (p / "empty").mkdir() or p / "empty", id="not a dataset folder"),
])
def test_cli_bad_data_one_line(tmp_path, capsys, make):
    with pytest.raises(SystemExit) as exc:
        main(["stats", "--data", str(make(tmp_path))])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_unlabelled_dataset_is_refused(tmp_path, capsys):
    seg = tiny_segment("s")
    DatasetFolder(tmp_path / "d").write_segment(dataclasses.replace(seg, labels=None))
    with pytest.raises(SystemExit) as exc:
        main(["stats", "--data", str(tmp_path / "d")])
    assert exc.value.code == 2
    assert "labels" in capsys.readouterr().err


# --- issue 11: the shape of the motion and the labels against the truth --------------------------

FRAMES = 13
DT = 0.1
EGO_TURN_DEG = 42.0


def _track(kind, **p):
    """World-frame position, heading, velocity and acceleration (each (FRAMES, ...)) of a motion."""
    t = np.arange(FRAMES) * DT
    if kind == "line":  # from p0 along heading h with speed v0 and acceleration a
        d = np.array([np.cos(p["h"]), np.sin(p["h"])])
        s = p.get("v0", 0.0) * t + 0.5 * p.get("a", 0.0) * t * t
        v = p.get("v0", 0.0) + p.get("a", 0.0) * t
        return (np.asarray(p["p0"]) + s[:, None] * d, np.full(FRAMES, p["h"]), v[:, None] * d,
                np.tile(p.get("a", 0.0) * d, (FRAMES, 1)))
    # a circle of radius r around c, counter-clockwise at speed v from angle th0
    w = p["v"] / p["r"]
    th = p["th0"] + w * t
    u = np.stack([np.cos(th), np.sin(th)], 1)
    n = np.stack([-np.sin(th), np.cos(th)], 1)
    return np.asarray(p["c"]) + p["r"] * u, th + np.pi / 2, p["v"] * n, -p["r"] * w * w * u


def _shape_segment(name, yaw_deg, objects):
    """A hand-made segment: ego at the origin with yaw ``yaw_deg`` (FRAMES,); labels in the
    vehicle frame of each frame; truth = labels + a known offset (static vs moving)."""
    ts = 1_000_000 + np.arange(FRAMES, dtype=np.int64) * 100_000
    yaw = np.deg2rad(yaw_deg)
    poses = np.stack([make_pose(0.0, 0.0, y) for y in yaw])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]

    def to_vehicle(vec):
        return np.concatenate([c * vec[:, :1] + s * vec[:, 1:], -s * vec[:, :1] + c * vec[:, 1:]], 1)

    cols = {k: [] for k in ("t", "box", "type", "v", "a", "id", "tv", "ta")}
    for oid, (otype, (pos, head, vel, accel)) in objects.items():
        box = np.zeros((FRAMES, 7))
        box[:, :2] = to_vehicle(pos)
        box[:, 3:6] = (4.0, 2.0, 1.5) if otype == 1 else (0.8, 0.8, 1.8)
        box[:, 6] = wrap_angle(head - yaw)
        v, a = to_vehicle(vel), to_vehicle(accel)
        moving = (np.linalg.norm(v, axis=1) >= 0.2)[:, None]
        cols["t"].append(ts)
        cols["box"].append(box)
        cols["type"].append(np.full(FRAMES, otype))
        cols["v"].append(v)
        cols["a"].append(a)
        cols["id"].append([oid] * FRAMES)
        cols["tv"].append(v + np.where(moving, [0.03, 0.04], [0.0, 0.02]))  # errors 0.05 / 0.02
        cols["ta"].append(a + np.where(moving, [0.0, 0.1], [0.04, 0.0]))  # errors 0.1 / 0.04
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    labels = BoxTable.from_columns(
        TableKind.LABELS, cat["t"], cat["box"], cat["type"], speed=cat["v"], accel=cat["a"],
        object_ids=cat["id"], num_lidar_points=np.full(len(cat["t"]), 50),
        extra={"sim_true_speed_x": cat["tv"][:, 0], "sim_true_speed_y": cat["tv"][:, 1],
               "sim_true_accel_x": cat["ta"][:, 0], "sim_true_accel_y": cat["ta"][:, 1]})
    dets = BoxTable.from_columns(TableKind.DETECTIONS, np.zeros(0, np.int64), np.zeros((0, 7)),
                                 np.zeros(0, np.int8), features=np.zeros((0, 4), np.float32))
    return Segment(name, ts, poses, dets, labels)


@pytest.fixture(scope="module")
def shape_stats():
    """Three segments with known answers (see each assertion)."""
    deg = np.deg2rad
    straight = _shape_segment("straight-ego", np.zeros(FRAMES), {
        # speeding up at 1.5 m/s^2: |a| >= 1, but no lateral acceleration
        "car-5deg": (1, _track("line", p0=(10.0, 5.0), h=deg(5.0), v0=5.0, a=1.5)),
        "car-parked-45deg": (1, _track("line", p0=(-8.0, 6.0), h=deg(45.0))),
        "car-parked-85deg": (1, _track("line", p0=(-8.0, -6.0), h=deg(85.0))),  # 5 deg off y
        # 4 m/s on r = 10 m: 0.4 rad/s, 1.6 m/s^2 lateral; heading 20 -> 47.5 deg (off the axes)
        "car-turning": (1, _track("circle", c=(0.0, -30.0), r=10.0, v=4.0, th0=deg(-70.0))),
        "ped-speeding-up": (2, _track("line", p0=(3.0, 3.0), h=1.0, v0=1.0, a=0.5)),
        "ped-walking": (2, _track("line", p0=(3.0, -3.0), h=2.0, v0=1.0)),
        "ped-standing": (2, _track("line", p0=(-3.0, 3.0), h=0.3)),
        "bike-turning": (4, _track("circle", c=(20.0, 20.0), r=10.0, v=4.0, th0=0.0)),
    })
    # the ego turns by 42 deg; a car drives straight along the world's x axis: in the vehicle
    # frame its heading turns (-42 deg), in the world it does not turn
    turning = _shape_segment("turning-ego", EGO_TURN_DEG * np.arange(FRAMES) / (FRAMES - 1), {
        "car-straight": (1, _track("line", p0=(5.0, 10.0), h=0.0, v0=5.0)),
        "ped-standing": (2, _track("line", p0=(-3.0, 3.0), h=0.3)),
    })
    # the ego turns by 35 deg and back: its yaw changes by 35 deg, though it ends where it began
    back = _shape_segment("ego-turns-back", 35.0 * (1.0 - np.abs(np.arange(FRAMES) - 6) / 6), {
        "ped-standing": (2, _track("line", p0=(-3.0, 3.0), h=0.3)),
    })
    return stats_of_segments([straight, turning, back])


def test_ego_yaw_change(shape_stats):
    overall = shape_stats["overall"]
    # changes of 0, 42 and 35 deg
    assert overall["ego_yaw_change_30deg_fraction"] == pytest.approx(2 / 3)
    assert overall["ego_yaw_change_deg"]["p50"] == pytest.approx(35.0)
    assert overall["ego_yaw_change_deg"]["p90"] == pytest.approx(35.0 + 0.8 * (EGO_TURN_DEG - 35.0))


def test_headings_off_the_ego_axes(shape_stats):
    veh = shape_stats["classes"]["vehicle"]["gt"]
    # 65 vehicle boxes: the 5 and 85 deg cars never, the 45 deg car and the turning car always, the
    # straight car under the turning ego once the ego's yaw passes 10 deg (3.5 deg per frame: 3..12)
    assert veh["heading_off_axis_10deg_fraction"] == pytest.approx((13 + 13 + 10) / 65)
    # moving (> 1 m/s): the 5 deg car, the turning car, the straight car under the turning ego
    assert veh["moving_above_1_heading_off_axis_10deg_fraction"] == pytest.approx((13 + 10) / 39)


def test_turning_and_lateral_acceleration(shape_stats):
    veh = shape_stats["classes"]["vehicle"]["gt"]
    # +-2 frames exist for frames 2..10 (9 per car); only the turning car turns in the world
    # frame (the straight car under the turning ego turns only in the vehicle frame)
    assert veh["moving_above_1_turning_0.15_fraction"] == pytest.approx(9 / 27)
    assert veh["moving_above_1_lateral_accel_1_fraction"] == pytest.approx(13 / 39)
    bike = shape_stats["classes"]["cyclist"]["gt"]
    assert bike["moving_above_1_turning_0.15_fraction"] == 1.0
    assert bike["moving_above_1_lateral_accel_1_fraction"] == 1.0


def test_pedestrian_accelerations(shape_stats):
    ped = shape_stats["classes"]["pedestrian"]["gt"]
    # moving (> 0.2 m/s): the walking and the speeding-up pedestrian; only the latter accelerates
    assert ped["moving_above_0.2_accel_above_0.3_fraction"] == pytest.approx(0.5)
    assert ped["moving_above_1_turning_0.15_fraction"] == 0.0


def test_label_error_against_the_truth(shape_stats):
    veh = shape_stats["classes"]["vehicle"]["gt"]
    ped = shape_stats["classes"]["pedestrian"]["gt"]
    # truth = labels + 0.05 m/s, 0.1 m/s^2 (moving) or 0.02 m/s, 0.04 m/s^2 (static) in norm
    assert veh["label_speed_error_mps"]["moving"] == pytest.approx(0.05)
    assert veh["label_speed_error_mps"]["static"] == pytest.approx(0.02)
    assert veh["label_speed_error_mps"]["all"] == pytest.approx((39 * 0.05 + 26 * 0.02) / 65)
    assert veh["label_accel_error_mps2"]["moving"] == pytest.approx(0.1)
    assert veh["label_accel_error_mps2"]["static"] == pytest.approx(0.04)
    assert ped["label_accel_error_mps2"]["all"] == pytest.approx((26 * 0.1 + 39 * 0.04) / 65)


def test_one_second_central_difference(shape_stats):
    gt = shape_stats["classes"]
    # exact for straight motion (also the accelerating pedestrian: a quadratic in time); on a
    # circle the 1 s chord is parallel to the tangent, shorter by v (1 - sin(w h) / (w h))
    assert gt["vehicle"]["gt"]["fd_1s_speed_error_median_mps"] == pytest.approx(0.0, abs=1e-9)
    assert gt["pedestrian"]["gt"]["fd_1s_speed_error_median_mps"] == pytest.approx(0.0, abs=1e-9)
    assert gt["cyclist"]["gt"]["fd_1s_speed_error_median_mps"] == pytest.approx(
        4.0 * (1.0 - np.sin(0.2) / 0.2))


def test_label_error_is_nan_without_truth_columns(tiny_dataset):
    out = compute_stats(tiny_dataset)
    assert math.isnan(out["classes"]["vehicle"]["gt"]["label_speed_error_mps"]["all"])
    assert out["overall"]["ego_yaw_change_30deg_fraction"] == 0.0
