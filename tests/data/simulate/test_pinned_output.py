"""The simulator's output is pinned: a shipped STT checkpoint was trained on a split simulated by
this code (``sttrack simulate --scenes 200 --seed 1000``), so a performance change must not move a
single bit of it.

The digest covers every array of one 200-frame segment of seed 1000 (strong) and one of the weak
profile (labels, detections, poses), hashed from their raw bytes, so it does not depend on the
Parquet writer. Re-pin only for an intended change of the world, and say so in the commit.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import pytest

from sttrack.data.io import BoxTable, Segment
from sttrack.data.simulate import SimConfig, scene_seed, simulate_segment

PINNED = {
    "strong": "ad8b331d63d7217ce5454e172ecce53e83bef7ac8eb1bdcfe5e5a46aee7ab1d1",
    "weak": "8baf5f465dd0baba0947e523fbe7b7f5327134f753409ecbd21b26d9982fe81b",
}


def _table_digest(h: Any, table: BoxTable) -> None:
    arrays = [table.timestamps_micros, table.boxes, table.types, table.speed, table.accel,
              table.scores, table.features, table.num_lidar_points, table.difficulty]
    for a in arrays:
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    if table.object_ids is not None:
        h.update("\0".join(table.object_ids.tolist()).encode())
    for name in sorted(table.extra):
        h.update(name.encode())
        col = table.extra[name]
        h.update("\0".join(map(str, col.tolist())).encode() if col.dtype == object
                 else np.ascontiguousarray(col).tobytes())


def segment_digest(seg: Segment) -> str:
    """SHA-256 of every array of a segment (labels, detections, poses)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(seg.timestamps_micros).tobytes())
    h.update(np.ascontiguousarray(seg.world_from_vehicle).tobytes())
    assert seg.labels is not None
    _table_digest(h, seg.labels)
    _table_digest(h, seg.detections)
    return h.hexdigest()


@pytest.mark.parametrize("profile", ["strong", "weak"])
def test_one_segment_of_seed_1000_is_bit_identical_to_the_pinned_digest(profile):
    cfg = SimConfig.for_profile(profile, frames=200)
    seg = simulate_segment("sim-s1000-0000", scene_seed(1000, 0), cfg)
    assert len(seg.labels) > 1000 and len(seg.detections) > 1000
    assert segment_digest(seg) == PINNED[profile]
