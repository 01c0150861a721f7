"""The viewer's per-box replay of the evaluation: hand-made cases and parity with the evaluator."""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.io import BoxTable, DatasetFolder, read_tracks_folder
from sttrack.data.schema import TableKind
from sttrack.metrics import evaluate
from sttrack.metrics.config import CLASS_KEYS, EvalConfig
from sttrack.types import TRACKED_TYPES
from sttrack.view.events import (
    GT_IGNORED,
    GT_MATCHED,
    GT_MISS,
    PR_FP,
    PR_MATCHED,
    PR_UNUSED,
    segment_events,
)

TS = np.arange(4, dtype=np.int64) * 100_000
CAR = [10.0, 0.0, 1.0, 4.5, 2.0, 1.6, 0.0]
NEAR = [10.3, 0.0, 1.0, 4.5, 2.0, 1.6, 0.0]  # IoU 0.88 with CAR
FAR = [40.0, 20.0, 1.0, 4.5, 2.0, 1.6, 0.0]
ALL = {k: 0.0 for k in CLASS_KEYS}


def labels(rows: list[tuple[int, str, list[float]]], points: int = 100) -> BoxTable:
    return BoxTable.from_columns(
        TableKind.LABELS, [TS[f] for f, _, _ in rows], np.array([b for _, _, b in rows]),
        [1] * len(rows), object_ids=[i for _, i, _ in rows],
        num_lidar_points=np.full(len(rows), points))


def tracks(rows: list[tuple[int, str, list[float]]], scores: list[float] | None = None) -> BoxTable:
    return BoxTable.from_columns(
        TableKind.TRACKS, [TS[f] for f, _, _ in rows], np.array([b for _, _, b in rows]),
        [1] * len(rows), object_ids=[i for _, i, _ in rows],
        scores=np.array(scores if scores is not None else [0.9] * len(rows)))


CASES = {
    "single id switch": (
        labels([(f, "a", CAR) for f in range(4)]),
        tracks([(0, "p1", CAR), (1, "p1", CAR), (2, "p2", CAR), (3, "p2", CAR)]),
        {"matches": 4, "fp": 0, "miss": 0, "mismatch": 1}, [0, 0, 1, 0]),
    "gt eviction": (
        labels([(0, "a", CAR), (1, "a", CAR), (2, "b", CAR), (3, "b", CAR)]),
        tracks([(f, "p", CAR) for f in range(4)]),
        {"matches": 4, "fp": 0, "miss": 0, "mismatch": 1}, [0, 0, 1, 0]),
    "miss and false positive": (
        labels([(f, "a", CAR) for f in range(4)]),
        tracks([(f, "p", FAR) for f in range(4)]),
        {"matches": 0, "fp": 4, "miss": 4, "mismatch": 0}, [0, 0, 0, 0]),
    "switch back after a gap": (
        labels([(f, "a", CAR) for f in range(4)]),
        tracks([(0, "p1", CAR), (1, "p2", CAR), (3, "p1", CAR)]),
        {"matches": 3, "fp": 0, "miss": 1, "mismatch": 2}, [0, 1, 1]),
    "memory keeps a lower-IoU pair": (
        labels([(0, "a", CAR), (1, "a", CAR)]),
        tracks([(0, "p1", CAR), (1, "p1", NEAR), (1, "p2", CAR)]),
        {"matches": 2, "fp": 1, "miss": 0, "mismatch": 0}, [0, 0, 0]),
    "a replaced pred is forgotten": (
        labels([(0, "a", CAR), (1, "a", CAR), (2, "b", CAR)]),
        tracks([(0, "p1", CAR), (1, "p2", CAR), (2, "p1", CAR)]),
        {"matches": 3, "fp": 0, "miss": 0, "mismatch": 1}, [0, 1, 0]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_hand_made_cases(name):
    lab, trk, expected, mismatches = CASES[name]
    ev = segment_events(lab, trk, TS, ALL)
    assert ev.counts() == expected
    assert ev.mismatches.tolist() == mismatches
    # The same case through the evaluator: the replay's totals are its counts.
    one_cutoff = EvalConfig(score_cutoffs=(0.0,))
    m = evaluate({"s": lab}, {"s": trk}, identity=False, config=one_cutoff).class_metrics()["vehicle"]
    n = m["num_objects_gt"]
    assert [round(m[k] * n) for k in ("fp", "miss", "mismatch")] == [
        expected["fp"], expected["miss"], expected["mismatch"]]


def test_rows_below_the_cutoff_and_duplicates_are_unused():
    lab = labels([(0, "a", CAR), (1, "a", CAR)])
    trk = tracks([(0, "p", CAR), (0, "p", CAR), (1, "p", CAR)], scores=[0.9, 0.9, 0.3])
    ev = segment_events(lab, trk, TS[:2], {**ALL, "vehicle": 0.5})
    assert ev.track_status.tolist() == [PR_MATCHED, PR_UNUSED, PR_UNUSED]
    assert ev.track_gt.tolist() == [0, -1, -1]
    assert ev.gt_status.tolist() == [GT_MATCHED, GT_MISS]
    assert ev.cutoffs["vehicle"] == 0.5


def test_level_and_points_decide_what_is_a_miss():
    few = labels([(0, "a", CAR)], points=3)  # LEVEL_2 by its point count
    none = labels([(0, "a", CAR)], points=0)  # dropped by the evaluation
    empty = BoxTable.empty(TableKind.TRACKS)
    assert segment_events(few, empty, TS[:1], ALL, level=2).gt_status.tolist() == [GT_MISS]
    assert segment_events(few, empty, TS[:1], ALL, level=1).gt_status.tolist() == [GT_IGNORED]
    assert segment_events(none, empty, TS[:1], ALL).gt_status.tolist() == [GT_IGNORED]


def test_track_of_an_untracked_class_is_unused():
    lab = labels([(0, "a", CAR)])
    trk = BoxTable.from_columns(TableKind.TRACKS, [TS[0]], np.array([CAR]), [3],
                                object_ids=["sign"], scores=np.array([0.9]))
    ev = segment_events(lab, trk, TS[:1], ALL)
    assert ev.track_status.tolist() == [PR_UNUSED] and ev.gt_status.tolist() == [GT_MISS]


@pytest.mark.filterwarnings("ignore:.*repeat an object_id")
def test_parity_with_the_evaluator_on_synthetic_tracks(sim_run):
    folder = DatasetFolder(sim_run["data"])
    totals = dict.fromkeys(("fp", "miss", "mismatch"), 0)
    for tracker in ("kf", "sh"):
        all_tracks = read_tracks_folder(sim_run[tracker])
        for name in folder.segment_names():
            seg = folder.read_segment(name)
            result = evaluate({name: seg.labels}, {name: all_tracks[name]}, identity=False)
            cut = dict(zip(CLASS_KEYS, result.best_cutoffs(), strict=True))
            ev = segment_events(seg.labels, all_tracks[name], seg.timestamps_micros, cut)
            trk = all_tracks[name]
            checked = 0
            for t in TRACKED_TYPES:
                m = result.class_metrics().get(t.key)
                if m is None:
                    continue
                n = m["num_objects_gt"]
                p = trk.types == t
                g = seg.labels.types == t
                got = {"fp": int((ev.track_status[p] == PR_FP).sum()),
                       "miss": int((ev.gt_status[g] == GT_MISS).sum()),
                       "mismatch": int(ev.mismatches[p].sum())}
                assert got == {k: round(m[k] * n) for k in got}, (tracker, name, t.key)
                totals = {k: totals[k] + got[k] for k in totals}
                matched = int((ev.gt_status[g] == GT_MATCHED).sum())
                assert matched == int((ev.track_status[p] == PR_MATCHED).sum())
                checked += 1
            assert checked >= 2
            # A matched track row points at a gt row of its frame and class.
            rows = np.flatnonzero(ev.track_gt >= 0)
            gts = ev.track_gt[rows]
            assert np.array_equal(trk.timestamps_micros[rows], seg.labels.timestamps_micros[gts])
            assert np.array_equal(trk.types[rows], seg.labels.types[gts])
    assert min(totals.values()) >= 5, totals  # every kind of event occurs
