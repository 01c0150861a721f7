"""End-to-end rules through the library entry point, on BoxTables with real 3D boxes."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from sttrack.errors import InputError
from sttrack.metrics import EvalConfig, EvalWarning, evaluate, format_tables

from .helpers import box, labels_table, tracks_table

V, P, CY = 1, 2, 4
Z2 = (0.0, 0.0)
T0, T1, T2 = 0, 100_000, 200_000


def gt(t, oid, typ, b, speed=Z2, accel=Z2, points=100, difficulty=0):
    return (t, oid, typ, b, speed, accel, points, difficulty)


def tr(t, oid, typ, b, score=0.9, speed=Z2, accel=Z2):
    return (t, oid, typ, b, score, speed, accel)


def run(gts, trs, level=2, config=None, warns=None):
    """DESIGN §4's dict of one segment; ``warns``: the one EvalWarning expected (else none)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EvalWarning)
        out = evaluate({"s": labels_table(gts)}, {"s": tracks_table(trs)}, level=level,
                       config=config).to_json()
    messages = [str(w.message) for w in caught if issubclass(w.category, EvalWarning)]
    if warns is None:
        assert messages == []
    else:
        assert len(messages) == 1 and warns in messages[0], messages
    return out


CAR = box(10.0)
PED = box(5.0, 3.0, 0.8, 0.8, 1.8)

CASES = [
    ("types never match across classes",
     [gt(T0, "a", V, CAR)], [tr(T0, "t", P, CAR)],
     {"vehicle": {"miss": 1.0, "fp": 0.0, "mota": 0.0}}),
    ("iou exactly at the threshold matches",  # 14 / 20 = 0.7
     [gt(T0, "a", V, box(0.0, length=17.0, width=1.0, height=1.0))],
     [tr(T0, "t", V, box(3.0, length=17.0, width=1.0, height=1.0))],
     {"vehicle": {"mota": 1.0, "motp": pytest.approx(0.3)}}),
    ("iou just below the threshold does not",
     [gt(T0, "a", V, box(0.0, length=17.0, width=1.0, height=1.0))],
     [tr(T0, "t", V, box(3.001, length=17.0, width=1.0, height=1.0))],
     {"vehicle": {"mota": 0.0, "score_cutoff": 0.91}}),  # best: drop the FP, keep the miss
    ("180 degree flipped track still matches",
     [gt(T0, "a", V, CAR)], [tr(T0, "t", V, box(10.0, yaw=np.pi - 1e-12))],
     {"vehicle": {"mota": 1.0}}),
    ("duplicate pred id: the first is kept, the other ignored",
     [gt(T0, "a", V, CAR)], [tr(T0, "t", V, CAR), tr(T0, "t", V, box(40.0))],
     {"vehicle": {"mota": 1.0, "fp": 0.0}, "warns": "1 track row(s) in 1 segment(s)"}),
    ("duplicate pred id: a bad first row is not replaced",
     [gt(T0, "a", V, CAR)], [tr(T0, "t", V, box(40.0)), tr(T0, "t", V, CAR)],
     {"vehicle": {"miss": 1.0}, "warns": "s: 1"}),
    ("duplicate pred id: resolved after the score cutoff",  # 0.31..0.80: the second row wins
     [gt(T0, "a", V, CAR)], [tr(T0, "t", V, box(40.0), 0.3), tr(T0, "t", V, CAR, 0.8)],
     {"vehicle": {"mota": 1.0, "fp": 0.0, "score_cutoff": 0.31, "idf1": 1.0, "hota": 1.0},
      "warns": "1 track row"}),
    ("the same pred id on two classes is two objects",
     [gt(T0, "a", V, CAR), gt(T0, "b", P, PED)], [tr(T0, "3", V, CAR), tr(T0, "3", P, PED)],
     {"vehicle": {"mota": 1.0}, "pedestrian": {"mota": 1.0, "fp": 0.0, "miss": 0.0}}),
    ("the same gt id on two classes is two objects",
     [gt(T0, "a", V, CAR), gt(T0, "a", P, PED)], [tr(T0, "t", V, CAR), tr(T0, "u", P, PED)],
     {"vehicle": {"mota": 1.0}, "pedestrian": {"mota": 1.0, "num_objects_gt": 1}}),
    ("gt without lidar points is dropped",
     [gt(T0, "a", V, CAR, points=0), gt(T0, "b", V, box(30.0))],
     [tr(T0, "t", V, CAR), tr(T0, "u", V, box(30.0))],
     {"vehicle": {"num_objects_gt": 1, "fp": 1.0, "mota": 0.0, "score_cutoff": 0.0}}),
    ("s-mota fails on velocity alone",
     [gt(T0, "a", V, CAR, speed=(5.0, 0.0))], [tr(T0, "t", V, CAR, speed=(6.0, 0.0))],
     {"vehicle": {"mota": 1.0, "s_mota": 0.0}}),
    ("s-mota fails on acceleration alone",
     [gt(T0, "a", V, CAR, accel=(0.0, 1.0))], [tr(T0, "t", V, CAR, accel=(0.0, -0.2))],
     {"vehicle": {"mota": 1.0, "s_mota": 0.0}}),
    ("s-mota passes just inside both thresholds",
     [gt(T0, "a", P, PED, speed=(1.0, 0.0), accel=(0.2, 0.0))],
     [tr(T0, "t", P, PED, speed=(1.49, 0.0), accel=(-0.29, 0.0))],
     {"pedestrian": {"s_mota": 1.0}}),
    ("null track motion counts as zero",
     [gt(T0, "a", P, PED, speed=(0.3, 0.0)), gt(T0, "b", P, box(20.0, 0.0, 0.8, 0.8, 1.8),
                                                speed=(0.6, 0.0))],
     [tr(T0, "t", P, PED, speed=(np.nan, np.nan), accel=(np.nan, np.nan)),
      tr(T0, "u", P, box(20.0, 0.0, 0.8, 0.8, 1.8), score=0.5, speed=(np.nan, np.nan))],
     {"pedestrian": {"mota": 1.0, "s_mota": 0.5}}),
    ("a class without gt is omitted",
     [gt(T0, "a", V, CAR)], [tr(T0, "t", V, CAR), tr(T0, "c", CY, box(-20.0))],
     {"vehicle": {"mota": 1.0}, "cyclist": None, "pedestrian": None}),
    ("empty frames between frames",
     [gt(T0, "a", V, CAR), gt(T2, "a", V, CAR)], [tr(T0, "t", V, CAR), tr(T2, "t", V, CAR)],
     {"vehicle": {"num_objects_gt": 2, "mota": 1.0, "mismatch": 0.0}}),
]


@pytest.mark.parametrize(("gts", "trs", "expected"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_rules(gts, trs, expected):
    expected = dict(expected)
    classes = run(gts, trs, warns=expected.pop("warns", None))["classes"]
    for cls, values in expected.items():
        if values is None:
            assert cls not in classes
            continue
        for key, value in values.items():
            assert classes[cls][key] == value, (cls, key)


LEVEL_GTS = [
    gt(T0, "easy", V, box(0.0), points=100),
    gt(T0, "hard", V, box(20.0), points=3),            # implied LEVEL_2
    gt(T0, "hard_set", V, box(40.0), points=3, difficulty=1),  # explicit LEVEL_1
    gt(T0, "hard_matched", V, box(60.0), points=2),     # LEVEL_2, matched
]
LEVEL_TRS = [tr(T0, "t1", V, box(0.0)), tr(T0, "t4", V, box(60.0))]


@pytest.mark.parametrize(("level", "num_gt", "miss"), [(1, 3, 1), (2, 4, 2)],
                         ids=["level 1 ignores unmatched level-2 gts", "level 2 counts them"])
def test_levels(level, num_gt, miss):
    m = run(LEVEL_GTS, LEVEL_TRS, level=level)["classes"]["vehicle"]
    assert m["num_objects_gt"] == num_gt
    assert m["miss"] * num_gt == pytest.approx(miss)
    assert m["fp"] == 0.0


def test_bad_level():
    with pytest.raises(InputError, match="level"):
        run(LEVEL_GTS, LEVEL_TRS, level=3)


def _scene(rng, frames=12, n=9, offset=0.0):
    gts, trs = [], []
    types = rng.choice([V, P, CY], n)
    pos = rng.uniform(-60, 60, (n, 2))
    vel = rng.normal(0, 3, (n, 2))
    for f in range(frames):
        t = f * 100_000
        for i in range(n):
            xy = pos[i] + vel[i] * f * 0.1
            size = (4.5, 2.0, 1.6) if types[i] == V else (0.9, 0.9, 1.8)
            b = box(xy[0], xy[1], *size, yaw=0.3 * i)
            gts.append(gt(t, f"g{i}", int(types[i]), b, speed=tuple(vel[i]),
                          points=int(rng.integers(1, 50))))
            if rng.uniform() < 0.85:
                noisy = list(b)
                noisy[0] += rng.normal(0, 0.15) + offset
                noisy[1] += rng.normal(0, 0.15)
                trs.append(tr(t, f"t{i}_{f // 5}", int(types[i]), noisy,
                              score=float(rng.uniform(0.2, 1.0)),
                              speed=tuple(vel[i] + rng.normal(0, 0.5, 2)),
                              accel=tuple(rng.normal(0, 0.4, 2))))
        if rng.uniform() < 0.5:
            trs.append(tr(t, f"fp{f}", V, box(*rng.uniform(-60, 60, 2)),
                          score=float(rng.uniform(0, 0.5))))
    return labels_table(gts), tracks_table(trs)


def test_perfect_tracks():
    lab, _ = _scene(np.random.default_rng(0))
    trk = tracks_table([tr(t, f"x{o}", typ, b, 1.0, s, a) for (t, o, typ, b, s, a, _, _) in [
        (int(lab.timestamps_micros[i]), lab.object_ids[i], int(lab.types[i]), lab.boxes[i],
         tuple(lab.speed[i]), tuple(lab.accel[i]), 0, 0) for i in range(len(lab))]])
    classes = evaluate({"s": lab}, {"s": trk}).to_json()["classes"]
    assert set(classes) == {"vehicle", "pedestrian", "cyclist"}
    for m in classes.values():
        assert (m["mota"], m["s_mota"], m["idf1"], m["hota"]) == (1.0, 1.0, 1.0, 1.0)
        assert (m["fp"], m["miss"], m["mismatch"]) == (0.0, 0.0, 0.0)
        assert m["motp"] == pytest.approx(0.0, abs=1e-9)
        for state in m["motp_s"].values():
            assert state["all"] == pytest.approx(0.0, abs=1e-9)
            assert state["num_large_errors"] == 0


def test_relabelling_track_ids_changes_nothing():
    lab, trk = _scene(np.random.default_rng(1))
    mapping = {old: f"renamed-{k}" for k, old in enumerate(np.unique(trk.object_ids)[::-1])}
    import dataclasses

    renamed = dataclasses.replace(trk, object_ids=np.array([mapping[i] for i in trk.object_ids],
                                                           dtype=object))
    a = evaluate({"s": lab}, {"s": trk})
    b = evaluate({"s": lab}, {"s": renamed})
    assert a.to_json() == b.to_json()
    assert np.array_equal(a.clear, b.clear)


def test_merging_shards_equals_evaluating_at_once():
    rng = np.random.default_rng(2)
    scenes = {f"s{i}": _scene(rng, offset=0.3 * i) for i in range(4)}
    labels = {k: v[0] for k, v in scenes.items()}
    tracks = {k: v[1] for k, v in scenes.items()}
    whole = evaluate(labels, tracks)
    first = evaluate({k: labels[k] for k in ("s0", "s1")}, {k: tracks[k] for k in ("s0", "s1")},
                     identity=False)
    second = evaluate({k: labels[k] for k in ("s2", "s3")}, {k: tracks[k] for k in ("s2", "s3")},
                      identity=False)
    merged = second.merge(first)
    assert np.array_equal(merged.clear, whole.clear)
    cutoffs = merged.best_cutoffs()
    ident = [evaluate({k: labels[k] for k in ks}, {k: tracks[k] for k in ks},
                      identity_cutoffs=cutoffs) for ks in (("s0", "s1"), ("s2", "s3"))]
    total = ident[0].merge(ident[1])
    assert total.to_json() == whole.to_json()
    assert json.dumps(total.to_json()) == json.dumps(whole.to_json())
    with pytest.raises(ValueError, match="cutoffs"):
        first.merge(ident[0])


def test_motp_s_errors_and_large_error_counts():
    gts = [gt(T0, "a", V, CAR, speed=(0.1, 0.0)), gt(T0, "b", V, box(30.0), speed=(2.0, 0.0)),
           gt(T0, "c", V, box(-30.0), speed=(9.0, 0.0))]
    trs = [tr(T0, "t", V, box(10.2), 0.95, speed=(0.4, 0.0)),
           tr(T0, "u", V, box(30.0), 0.5, speed=(3.5, 0.0)),
           tr(T0, "v", V, box(-30.0), 0.5, speed=(9.0, 0.0), accel=(0.0, 1.2))]
    m = run(gts, trs)["classes"]["vehicle"]
    assert m["mota"] == 1.0
    assert m["motp_s"]["position"]["static"] == pytest.approx(0.2)
    assert m["motp_s"]["position"]["all"] == pytest.approx(0.2 / 3)
    vel = m["motp_s"]["velocity"]
    assert (vel["static"], vel["slow"], vel["fast"]) == (pytest.approx(0.3), pytest.approx(1.5),
                                                         pytest.approx(0.0))
    assert vel["all"] == pytest.approx(0.6)
    assert vel["num_large_errors"] == 1
    acc = m["motp_s"]["acceleration"]
    assert acc["fast"] == pytest.approx(1.2) and acc["num_large_errors"] == 1
    # Only the static pair passes both state tests: S-MOTA drops the two others' tracks.
    assert m["s_mota"] == pytest.approx(1 / 3)
    assert m["s_mota_score_cutoff"] == pytest.approx(0.51)
    assert m["score_cutoff"] == 0.0


def test_range_bins_split_gts_and_preds():
    gts = [gt(T0, "near", V, box(10.0)), gt(T0, "mid", V, box(40.0)), gt(T0, "far", V, box(70.0))]
    trs = [tr(T0, "t", V, box(10.0)), tr(T0, "u", V, box(40.0)), tr(T0, "fp", V, box(0.0, 45.0), 0.3)]
    result = evaluate({"s": labels_table(gts)}, {"s": tracks_table(trs)})
    bins = result.range_bins()
    assert list(bins) == ["0-30", "30-50", "50+"]
    assert bins["0-30"]["vehicle"]["mota"] == 1.0
    assert bins["30-50"]["vehicle"]["fp"] == 0.0  # the FP is dropped at the best cutoff
    assert bins["30-50"]["vehicle"]["score_cutoff"] == pytest.approx(0.31)
    assert bins["50+"]["vehicle"]["miss"] == 1.0
    assert result.to_json()["classes"]["vehicle"]["num_objects_gt"] == 3


def test_json_has_exactly_the_design_keys():
    lab, trk = _scene(np.random.default_rng(3))
    out = evaluate({"s": lab}, {"s": trk}).to_json()
    assert list(out) == ["level", "classes"]
    for m in out["classes"].values():
        assert list(m) == ["num_objects_gt", "mota", "motp", "fp", "miss", "mismatch",
                           "score_cutoff", "s_mota", "s_mota_score_cutoff", "idf1", "hota",
                           "motp_s"]
        assert list(m["motp_s"]) == ["position", "velocity", "acceleration"]
        for s in m["motp_s"].values():
            assert list(s) == ["static", "slow", "fast", "all", "num_large_errors"]
    json.dumps(out, allow_nan=False)
    text = format_tables(evaluate({"s": lab}, {"s": trk}))
    assert "S-MOTA" in text and "vehicle" in text


def test_segment_without_tracks_warns_once_and_counts_misses():
    gts = [gt(T0, "a", V, CAR), gt(T1, "a", V, CAR)]
    with pytest.warns(EvalWarning, match="1 labelled segment") as record:
        out = evaluate({"s": labels_table(gts), "z": labels_table(gts)},
                       {"s": tracks_table([tr(T0, "t", V, CAR), tr(T1, "t", V, CAR)])}).to_json()
    assert len([w for w in record if issubclass(w.category, EvalWarning)]) == 1
    m = out["classes"]["vehicle"]
    assert m["num_objects_gt"] == 4 and m["miss"] == 0.5


@pytest.mark.parametrize(("which", "change", "message"), [
    ("tracks", {"boxes": (1, 4, np.nan)}, "tracks['s'], column 'width', row 1"),
    ("tracks", {"boxes": (0, 0, np.inf)}, "tracks['s'], column 'center_x', row 0"),
    ("tracks", {"scores": (1, 1.5)}, "tracks['s'], column 'score', row 1"),
    ("labels", {"object_ids": (1, "a")}, "labels['s'], column 'object_id', row 1"),
], ids=["nan box", "inf box", "score above 1", "duplicate gt id"])
def test_bad_in_memory_input(which, change, message):
    import dataclasses

    lab = labels_table([gt(T0, "a", V, CAR), gt(T0, "b", V, box(30.0))])
    trk = tracks_table([tr(T0, "t", V, CAR), tr(T0, "u", V, box(30.0))])
    table = lab if which == "labels" else trk
    (field, (*index, value)), = change.items()
    arr = getattr(table, field).copy()
    arr[tuple(index)] = value
    table = dataclasses.replace(table, **{field: arr})
    lab, trk = (table, trk) if which == "labels" else (lab, table)
    with pytest.raises(InputError) as exc:
        evaluate({"s": lab}, {"s": trk})
    assert message in str(exc.value)


def test_tracks_for_unknown_segment_is_an_error():
    with pytest.raises(InputError, match="no labels"):
        evaluate({"s": labels_table([gt(T0, "a", V, CAR)])},
                 {"s": tracks_table([]), "other": tracks_table([])})


def test_config_from_toml(tmp_path):
    path = tmp_path / "eval.toml"
    path.write_text('[iou_threshold]\nvehicle = 0.5\npedestrian = 0.5\ncyclist = 0.5\n')
    config = EvalConfig.from_toml(path)
    assert config.iou_threshold["vehicle"] == 0.5
    # IoU 1/3 (half overlap) matches at neither; a 0.6 IoU vehicle matches only at 0.5.
    gts = [gt(T0, "a", V, box(0.0, length=4.0, width=1.0, height=1.0))]
    trs = [tr(T0, "t", V, box(1.0, length=4.0, width=1.0, height=1.0))]  # IoU 3/5
    assert run(gts, trs)["classes"]["vehicle"]["mota"] == 0.0
    assert run(gts, trs, config=config)["classes"]["vehicle"]["mota"] == 1.0
    with pytest.raises(ValueError, match="keys"):
        EvalConfig(iou_threshold={"vehicle": 0.7})
