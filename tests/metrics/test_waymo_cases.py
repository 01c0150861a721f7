"""Waymo's own tracking-metric test cases, ported: every case of ``mot_test.cc`` and
``tracking_metrics_test.cc`` (waymo-open-dataset, ``src/waymo_open_dataset/metrics/``; a copy for
reference is in ``shared/reference/waymo-metrics/``), with its boxes, ids, scores and expected
counts, run through our evaluator. Test ids are Waymo's test names.

Waymo builds every object as a vehicle box centred at ``(center_x, 0, 0)``, 1 m wide and high and
``iou * 100`` m long: a pred of length ``100 * iou`` on a gt of length 100 at the same centre has
3D IoU ``iou``, and boxes 200 m apart do not overlap. Their test config (``BuildDefaultConfig``)
uses IoU threshold 0.5 for every class and the 10 score cutoffs 0.0, 0.1, ..., 0.9; MOTTest calls
the matcher directly (no score filter: their preds have the default score 0).

Where a case cannot be expressed under DESIGN §5 as it stands, the test says so and checks what
our semantics give instead (see docs/evaluation.md, "Waymo's test cases").
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sttrack.errors import InputError
from sttrack.metrics import EvalConfig, EvalWarning, evaluate
from sttrack.metrics.clear import MOTA, S_MOTA
from sttrack.metrics.matching import (
    F_FP,
    F_MATCHES,
    F_MISMATCH,
    F_MISS,
    F_NUM_GT,
    F_SUM_1M_IOU,
    FIXED_POINT,
)

from .helpers import labels_table, tracks_table

VEHICLE = 1
FRAME_MICROS = 100_000


def obj(oid: str, iou: float, center_x: float, score: float = 0.0) -> tuple:
    """Waymo's ``BuildObject``: (id, box, score); the length is computed in float32 as in C++."""
    length = float(np.float32(np.float32(iou) * np.float32(100)))
    return oid, [float(np.float32(center_x)), 0.0, 0.0, length, 1.0, 1.0, 0.0], score


def waymo_config(cutoffs: tuple[float, ...]) -> EvalConfig:
    """Waymo's test config: IoU 0.5 for every class, the given score cutoffs."""
    half = {"vehicle": 0.5, "pedestrian": 0.5, "cyclist": 0.5}
    return EvalConfig(iou_threshold=half, score_cutoffs=cutoffs)


MOT_CONFIG = waymo_config((0.0,))
TEN_CUTOFFS = tuple(0.1 * i for i in range(10))  # BuildDefaultConfig: 0.1 * i as float32


def tables(frames: list[tuple[list[tuple], list[tuple]]], points: int = 100):
    """Labels and tracks of one segment from Waymo's per-frame ``(pds, gts)`` lists."""
    gts, trs = [], []
    for f, (pds, gs) in enumerate(frames):
        t = f * FRAME_MICROS
        gts += [(t, oid, VEHICLE, b, (0.0, 0.0), (0.0, 0.0), points, 0) for oid, b, _ in gs]
        trs += [(t, oid, VEHICLE, b, s, (0.0, 0.0), (0.0, 0.0)) for oid, b, s in pds]
    return labels_table(gts), tracks_table(trs)


def raw_counts(frames, config: EvalConfig = MOT_CONFIG, metric: int = MOTA) -> list[dict]:
    """Waymo's ``TrackingMeasurement`` of the vehicle class at every cutoff of ``config``."""
    lab, trk = tables(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("error", EvalWarning)
        clear = evaluate({"s": lab}, {"s": trk}, config=config, identity=False).clear
    rows = clear[0, 0, metric]  # vehicle, all ranges
    return [{"num_fps": int(r[F_FP]), "num_misses": int(r[F_MISS]),
             "num_mismatches": int(r[F_MISMATCH]), "num_matches": int(r[F_MATCHES]),
             "num_objects_gt": int(r[F_NUM_GT]), "matching_cost": r[F_SUM_1M_IOU] / FIXED_POINT}
            for r in rows]


def per_frame_details(frames) -> list[tuple[int, int, int]]:
    """Per frame, the sizes of Waymo's details: (tp pairs, fn gt ids, fp pred ids).

    Each frame's counts are those of the frames up to it minus those of the frames before it
    (matching never looks ahead).
    """
    out, before = [], {"num_matches": 0, "num_misses": 0, "num_fps": 0}
    for f in range(1, len(frames) + 1):
        now = raw_counts(frames[:f])[0]
        out.append((now["num_matches"] - before["num_matches"],
                    now["num_misses"] - before["num_misses"], now["num_fps"] - before["num_fps"]))
        before = now
    return out


def three_pairs(gt_x: tuple[float, float, float]) -> tuple[list[tuple], list[tuple]]:
    """Mismatch's frames: h1, h2, h3 at x = 0, 200, 400; o1, o2, o3 at ``gt_x``."""
    return ([obj("h1", 0.8, 0.0), obj("h2", 0.8, 200.0), obj("h3", 0.8, 400.0)],
            [obj(f"o{i + 1}", 1.0, x) for i, x in enumerate(gt_x)])


def one_pair(pred: str) -> tuple[list[tuple], list[tuple]]:
    return [obj(pred, 0.8, 0.0)], [obj("o1", 1.0, 0.0)]


TWO_GTS_T0 = ([obj("h1", 0.8, 0.0), obj("h2", 0.8, 200.0)],
              [obj("o1", 1.0, 0.0), obj("o2", 1.0, 200.0)])

# (Waymo's MOTTest name, frames as (pds, gts), expected totals, expected per-frame details).
MOT_CASES = [
    ("MissAndFalsePositive",  # MOT paper Figure 2(a)
     [([obj("h1", iou, 0.0)], [obj("o1", 1.0, 0.0)]) for iou in (0.8, 0.6, 0.4)],
     {"num_fps": 1, "num_misses": 1, "num_mismatches": 0, "num_matches": 2,
      "num_objects_gt": 3, "matching_cost": 0.2 + 0.4},
     [(1, 0, 0), (1, 0, 0), (0, 1, 1)]),
    ("Mismatch",  # Figure 2(b): h1/h2 switch at t3, h2/h3 at t5; a switch costs 2 mismatches
     [three_pairs((0.0, 200.0, 400.0))] * 3 + [three_pairs((200.0, 0.0, 400.0))] * 2
     + [three_pairs((200.0, 400.0, 0.0))] * 3,
     {"num_fps": 0, "num_misses": 0, "num_mismatches": 2 * 2, "num_matches": 8 * 3,
      "num_objects_gt": 8 * 3, "matching_cost": 0.2 * 8 * 3},
     [(3, 0, 0)] * 8),
    ("SequenceLevelBestIsNotIdeal_Case1",  # Figure 2(c)
     [one_pair("h1")] * 2 + [one_pair("h2")] * 7,
     {"num_fps": 0, "num_misses": 0, "num_mismatches": 1, "num_matches": 9,
      "num_objects_gt": 9, "matching_cost": 0.2 * 9},
     [(1, 0, 0)] * 9),
    ("SequenceLevelBestIsNotIdeal_Case2",
     [one_pair("h1")] * 4 + [one_pair("h2")] * 5,
     {"num_fps": 0, "num_misses": 0, "num_mismatches": 1, "num_matches": 9,
      "num_objects_gt": 9, "matching_cost": 0.2 * 9},
     [(1, 0, 0)] * 9),
    ("CorrectReinitialization",  # Figure 2(d): o1 keeps h1 across its gap, h2 is the FP
     [one_pair("h1"), ([], [obj("o1", 1.0, 0.0)]),
      ([obj("h1", 0.8, 0.0), obj("h2", 0.9, 0.0)], [obj("o1", 1.0, 0.0)])],
     {"num_fps": 1, "num_misses": 1, "num_mismatches": 0, "num_matches": 2,
      "num_objects_gt": 3, "matching_cost": 0.2 * 2},
     [(1, 0, 0), (0, 1, 0), (1, 0, 1)]),
    ("Mismatch_GT_Eviction",  # t0: o1->h1, o2->h2; t1: o1->h2 (o2 absent: evicted)
     [TWO_GTS_T0, ([obj("h2", 0.8, 0.0)], [obj("o1", 1.0, 0.0)])],
     {"num_fps": 0, "num_misses": 0, "num_mismatches": 2, "num_matches": 3,
      "num_objects_gt": 3, "matching_cost": 0.2 * 3},
     [(2, 0, 0), (1, 0, 0)]),
    ("Missmatch_Miss_GT_Eviction",  # t1: o1->h2, o2 present and missed: no eviction
     [TWO_GTS_T0, ([obj("h2", 0.8, 0.0)], [obj("o1", 1.0, 0.0), obj("o2", 1.0, 200.0)])],
     {"num_fps": 0, "num_misses": 1, "num_mismatches": 1, "num_matches": 3,
      "num_objects_gt": 4, "matching_cost": 0.2 * 3},
     [(2, 0, 0), (1, 1, 0)]),
]


@pytest.mark.parametrize(("frames", "expected", "details"), [c[1:] for c in MOT_CASES],
                         ids=[c[0] for c in MOT_CASES])
def test_mot_cases(frames, expected, details):
    got = raw_counts(frames)[0]
    assert got["matching_cost"] == pytest.approx(expected["matching_cost"], abs=1e-6)
    assert {k: v for k, v in got.items() if k != "matching_cost"} == {
        k: v for k, v in expected.items() if k != "matching_cost"}
    assert per_frame_details(frames) == details
    # Without motion, S-MOTA's pairs are MOTA's.
    assert raw_counts(frames, metric=S_MOTA) == raw_counts(frames)


# TrackingMetricsTest.OneShard: scores 0.6 (h1) and 0.7 (h2); the gts' scores are irrelevant.
ONE_SHARD = [
    ([obj("h1", 0.9, 0.0, 0.6), obj("h2", 0.9, 200.0, 0.7)],
     [obj("o1", 1.0, 0.0, 1.0), obj("o2", 1.0, 200.0, 1.0)]),
    ([obj("h2", 0.9, 0.0, 0.7)],
     [obj("o1", 1.0, 0.0, 1.0), obj("o2", 1.0, 200.0, 1.0)]),
]


@pytest.mark.parametrize("shards", [1, 2], ids=["OneShard", "OneShard (two sequences)"])
def test_tracking_metrics_one_shard(shards):
    """Waymo's ONE_SHARD breakdown pools every type; all of this case's objects are vehicles."""
    config = waymo_config(TEN_CUTOFFS)
    counts = raw_counts(ONE_SHARD, config)
    assert len(counts) == 10
    for i in range(7):  # cutoffs 0.0 .. 0.6: t0 o1->h1, o2->h2; t1 o1->h2 (switch), o2 missed
        assert counts[i]["matching_cost"] == pytest.approx(0.1 * 3, abs=1e-6)
        assert {k: v for k, v in counts[i].items() if k != "matching_cost"} == {
            "num_misses": 1, "num_mismatches": 1, "num_fps": 0, "num_matches": 3,
            "num_objects_gt": 4}
    # 0.7: h1 is filtered; o1 -> h2 at t1 is no mismatch (o2, h2's gt, is in the frame).
    assert counts[7]["matching_cost"] == pytest.approx(0.1 * 2, abs=1e-6)
    assert {k: v for k, v in counts[7].items() if k != "matching_cost"} == {
        "num_misses": 2, "num_mismatches": 0, "num_fps": 0, "num_matches": 2,
        "num_objects_gt": 4}
    for i in (8, 9):
        assert counts[i] == {"num_misses": 4, "num_mismatches": 0, "num_fps": 0,
                             "num_matches": 0, "num_objects_gt": 4, "matching_cost": 0.0}
    # ComputeTrackingMetrics over {pds, pds}: the best cutoff is the lowest of the MOTA ties.
    lab, trk = tables(ONE_SHARD)
    names = [f"seq{i}" for i in range(2)]
    parts = [evaluate({n: lab}, {n: trk}, config=config) for n in names]
    result = parts[0].merge(parts[1]) if shards == 2 else evaluate(
        dict.fromkeys(names, lab), dict.fromkeys(names, trk), config=config)
    m = result.to_json()["classes"]["vehicle"]
    assert m["score_cutoff"] == 0.0
    assert m["num_objects_gt"] == 8
    assert (m["miss"], m["mismatch"], m["fp"], m["mota"]) == (2 / 8, 2 / 8, 0.0, 4 / 8)
    assert m["motp"] == pytest.approx(0.1, abs=1e-6)


def _create_objects(sizes: list[tuple[int, int]], score_scale: float = 1.0) -> list[tuple]:
    """Waymo's ``CreateObjects``: ids ``"{i}_{type}"``, all boxes alike, score ``i / 2``.

    ``BuildObject`` sets ``TYPE_VEHICLE`` whatever the requested type, which only names the id.
    """
    return [obj(f"{i}_{typ}", 0.8, 0.0, i / len(sizes) * score_scale)
            for typ, n in sizes for i in range(n)]


def _multiple_shards(score_scale: float) -> tuple[dict, dict]:
    pds = [_create_objects([(1, 10), (2, 10)], score_scale),
           _create_objects([(1, 20), (2, 10)], score_scale)]
    gts = [_create_objects([(1, 10), (2, 10)]), _create_objects([(1, 30), (2, 10)])]
    lab, trk = tables(list(zip(pds, gts, strict=True)))
    return {"a": lab, "b": lab}, {"a": trk, "b": trk}


def test_tracking_metrics_multiple_shards_scores_above_one_are_rejected():
    """MultipleShards' scores are ``i / 2`` up to 14.5; our tracks schema needs [0, 1]."""
    labels, tracks = _multiple_shards(1.0)
    with pytest.raises(InputError) as info:
        evaluate(labels, tracks, config=waymo_config(TEN_CUTOFFS))
    assert "tracks['a'], column 'score', row 3" in str(info.value)  # vehicle i=3: 1.5


@pytest.mark.parametrize("level", [1, 2])
def test_tracking_metrics_multiple_shards(level):
    """MultipleShards (OBJECT_TYPE breakdown × LEVEL_1, LEVEL_2) with the scores scaled into
    [0, 1]. Waymo expects 1 + 4 × 2 metrics (ONE_SHARD, then every type at both levels, empty
    ones included); we report one level per run and only classes with ground truth, and every
    object here is a vehicle. Identical boxes tie every pair at IoU 1, but the counts do not
    depend on how the ties are broken: all 20 pairs of t0 are kept at t1 and the 10 extra preds
    of t1 go to gts without memory."""
    labels, tracks = _multiple_shards(1.0 / 14.5)
    cutoffs = (0.0, 0.25, 0.5, 0.75, 1.0)  # Waymo derives 5 cutoffs from the scores; we fix them
    result = evaluate(labels, tracks, config=waymo_config(cutoffs), level=level)
    classes = result.to_json()["classes"]
    assert list(classes) == ["vehicle"]
    m = classes["vehicle"]
    assert (m["num_objects_gt"], m["score_cutoff"], m["fp"], m["mismatch"]) == (120, 0.0, 0.0,
                                                                                0.0)
    assert m["miss"] == 20 / 120 and m["mota"] == 1 - 20 / 120
    assert m["motp"] == pytest.approx(0.0, abs=1e-9)
    # Each shard alone gives half the counts; merged they give the whole.
    halves = [evaluate({k: labels[k]}, {k: tracks[k]}, config=waymo_config(cutoffs),
                       level=level, identity=False) for k in ("a", "b")]
    assert np.array_equal(halves[0].merge(halves[1]).clear, result.clear)
    assert np.array_equal(2 * halves[0].clear, result.clear)


def test_finding_gts_without_lidar_points_are_dropped():
    """Waymo's test protos leave ``num_lidar_points_in_box`` unset (0); DESIGN §5 drops such
    gts, so the ported cases give every gt 100 points (LEVEL_1). With 0 they leave no gt."""
    lab, trk = tables(MOT_CASES[0][1], points=0)
    assert evaluate({"s": lab}, {"s": trk}, config=MOT_CONFIG).to_json()["classes"] == {}


def test_finding_default_vehicle_threshold_is_stricter_than_waymo_test_config():
    """Their config matches at IoU 0.5 for every class; ours (DESIGN §5) needs 0.7 for vehicles,
    so MissAndFalsePositive's IoU-0.6 frame is a miss and an FP under the default config."""
    lab, trk = tables(MOT_CASES[0][1])
    clear = evaluate({"s": lab}, {"s": trk}, config=EvalConfig(score_cutoffs=(0.0,)),
                     identity=False).clear[0, 0, MOTA, 0]
    assert (clear[F_MATCHES], clear[F_MISS], clear[F_FP]) == (1, 2, 2)
