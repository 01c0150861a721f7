"""Ids are compared within one class (DESIGN §5): invariance properties on random segments.

Each class is its own breakdown, as in Waymo's metric, so what another class does with its ids
must not move any number: renaming pred ids by any per-class bijection (ids colliding across
classes included), interleaving the rows of different classes within a frame in any order, and
a tracks table made of per-class trackers that each number their tracks from 0 all give the
same counts, bit for bit. The random segments hold id switches, repeated pred ids within a class
and frame (resolved per cutoff) and overlapping boxes (multi-candidate matching).
"""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sttrack.data.io import BoxTable
from sttrack.metrics import EvalResult, EvalWarning, evaluate

from .helpers import labels_table, tracks_table

TYPES = (1, 2, 4)
SIZES = {1: (4.5, 2.0, 1.6), 2: (0.9, 0.9, 1.8), 4: (1.8, 0.7, 1.7)}


def random_segment(seed: int) -> tuple[BoxTable, BoxTable]:
    """A few frames of crowded vehicles, pedestrians and cyclists with noisy, switching,
    sometimes repeated track ids (unique across classes, e.g. ``v3``, ``p3``)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 12))
    types = rng.choice(TYPES, n)
    pos = rng.uniform(-6, 6, (n, 2))
    vel = rng.normal(0, 2, (n, 2))
    track_of = np.arange(n)
    next_track = n
    gts, trs = [], []
    for f in range(int(rng.integers(2, 7))):
        t = f * 100_000
        for i in range(n):
            if rng.uniform() < 0.15:
                continue
            xy = pos[i] + vel[i] * 0.1 * f
            b = [xy[0], xy[1], 0.0, *SIZES[int(types[i])], 0.2 * i]
            gts.append((t, f"g{i}", int(types[i]), b, tuple(vel[i]), (0.0, 0.0),
                        int(rng.integers(1, 30)), 0))
            if rng.uniform() < 0.1:
                track_of[i] = next_track
                next_track += 1
            for _ in range(1 + int(rng.uniform() < 0.15)):  # sometimes a repeated id
                noisy = list(b)
                noisy[0] += rng.normal(0, 0.3)
                noisy[1] += rng.normal(0, 0.3)
                trs.append((t, f"{'vpxxc'[int(types[i])]}{track_of[i]}", int(types[i]), noisy,
                            float(np.round(rng.uniform(0.05, 1.0), 2)),
                            tuple(vel[i] + rng.normal(0, 0.4, 2)),
                            tuple(rng.normal(0, 0.4, 2))))
        for _ in range(int(rng.integers(0, 3))):
            typ = int(rng.choice(TYPES))
            trs.append((t, f"fp{f}_{len(trs)}", typ,
                        [*rng.uniform(-7, 7, 2), 0.0, *SIZES[typ], 0.0],
                        float(np.round(rng.uniform(0.0, 0.6), 2)), (0.0, 0.0), (0.0, 0.0)))
    return labels_table(gts), tracks_table(trs)


def _evaluate(lab: BoxTable, trk: BoxTable) -> tuple[EvalResult, list[int]]:
    """The result, and the duplicate-row counts its warnings report."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EvalWarning)
        result = evaluate({"s": lab}, {"s": trk})
    counts = [int(re.match(r"(\d+) track row", str(w.message)).group(1))  # type: ignore[union-attr]
              for w in caught if issubclass(w.category, EvalWarning)]
    return result, counts


def _same(a: tuple[EvalResult, list[int]], b: tuple[EvalResult, list[int]]) -> None:
    assert np.array_equal(a[0].clear, b[0].clear)
    assert np.array_equal(a[0].identity, b[0].identity)
    assert np.array_equal(a[0].hota, b[0].hota)
    assert a[0].to_json() == b[0].to_json()
    assert a[1] == b[1]


def _renamed(table: BoxTable, names: dict[tuple[int, str], str]) -> BoxTable:
    assert table.object_ids is not None
    ids = [names[(int(t), i)] for t, i in zip(table.types, table.object_ids, strict=True)]
    return dataclasses.replace(table, object_ids=np.array(ids, dtype=object))


def per_class_bijection(table: BoxTable, rng: np.random.Generator) -> BoxTable:
    """Each class's ids mapped to a random permutation of "0", "1", ...: ids collide across
    classes (vehicle "3" and pedestrian "3")."""
    assert table.object_ids is not None
    names = {}
    for typ in TYPES:
        ids = sorted(set(table.object_ids[table.types == typ]))
        for old, new in zip(ids, rng.permutation(len(ids)), strict=True):
            names[(typ, old)] = str(new)
    return _renamed(table, names)


def per_class_trackers(table: BoxTable) -> BoxTable:
    """The table as per-class trackers write it: each class numbers its tracks 0, 1, ... in
    order of appearance, and the classes' rows follow one another within each frame."""
    assert table.object_ids is not None
    names: dict[tuple[int, str], str] = {}
    counters = dict.fromkeys(TYPES, 0)
    for typ, oid in zip(table.types, table.object_ids, strict=True):
        if (int(typ), oid) not in names:
            names[(int(typ), oid)] = str(counters[int(typ)])
            counters[int(typ)] += 1
    renamed = _renamed(table, names)
    order = np.lexsort((np.arange(len(table)), table.types, table.timestamps_micros))
    return renamed.take(order)


def interleave_classes(table: BoxTable, rng: np.random.Generator) -> BoxTable:
    """Rows of different classes in a random order within each frame; within a class the file
    order (which decides between repeated ids) is kept."""
    key = rng.uniform(size=len(table))
    # Keep each class's rows in order: sort each class's random keys, hand them out in order.
    for typ in TYPES:
        rows = np.flatnonzero(table.types == typ)
        for t in np.unique(table.timestamps_micros[rows]):
            r = rows[table.timestamps_micros[rows] == t]
            key[r] = np.sort(key[r])
    order = np.lexsort((key, table.timestamps_micros))
    return table.take(order)


SEEDS = st.integers(0, 2**32 - 1)


@settings(max_examples=25, deadline=None)
@given(SEEDS)
def test_per_class_renaming_with_collisions_changes_no_metric(seed):
    lab, trk = random_segment(seed)
    rng = np.random.default_rng(seed + 1)
    _same(_evaluate(lab, trk), _evaluate(per_class_bijection(lab, rng),
                                         per_class_bijection(trk, rng)))


@settings(max_examples=25, deadline=None)
@given(SEEDS)
def test_interleaving_classes_within_frames_changes_no_metric(seed):
    lab, trk = random_segment(seed)
    rng = np.random.default_rng(seed + 2)
    colliding = per_class_bijection(trk, rng)  # so that a cross-class "duplicate" could bite
    _same(_evaluate(lab, colliding), _evaluate(interleave_classes(lab, rng),
                                               interleave_classes(colliding, rng)))


@settings(max_examples=25, deadline=None)
@given(SEEDS)
def test_per_class_trackers_numbered_from_zero_change_no_metric(seed):
    lab, trk = random_segment(seed)
    _same(_evaluate(lab, trk), _evaluate(lab, per_class_trackers(trk)))


def test_random_segments_exercise_what_the_properties_are_about():
    """The generator makes repeated ids, collisions after renaming and multi-candidate frames."""
    from sttrack.metrics.sequence import duplicate_count, first_per_frame, id_codes

    lab, trk = random_segment(3)
    assert duplicate_count(trk) > 0
    renamed = per_class_trackers(trk)
    codes = id_codes(renamed.object_ids)
    cross = ~first_per_frame(renamed.timestamps_micros, codes)  # ignoring the class
    assert cross.sum() > duplicate_count(renamed)
