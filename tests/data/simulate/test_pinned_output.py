"""The simulator's output is pinned: a shipped STT checkpoint was trained on a split simulated by
this code (``sttrack simulate --scenes 200 --seed 1000``), so a performance change must not move a
single bit of it.

The digest covers every array of one 200-frame segment of seed 1000 (strong) and one of the weak
profile (labels, detections, poses), hashed from their raw bytes, so it does not depend on the
Parquet writer. Re-pin only for an intended change of the world, and say so in the commit.

The bytes are those of one numpy SIMD level: numpy's float64 ``exp`` / ``log`` / ``sin`` ... loops
are dispatched on the CPU's features (AVX-512, AVX2 + FMA3, the SSE baseline), and their last bits
differ between the levels (measured 2026-12-17: an AMD EPYC with AVX2 gives other digests than the
AVX-512 Intel Xeon they were first pinned on, and ``NPY_DISABLE_CPU_FEATURES`` moves them again).
So the digest is pinned per level; a machine of the same level gives the same bytes.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import pytest

from sttrack.data.io import BoxTable, Segment
from sttrack.data.simulate import SimConfig, scene_seed, simulate_segment

PINNED = {
    # first pinned on an Intel Xeon (AVX-512), session 4 (commit 1ea43b0), and green in CI since
    "x86-64-v4": {
        "strong": "ad8b331d63d7217ce5454e172ecce53e83bef7ac8eb1bdcfe5e5a46aee7ab1d1",
        "weak": "8baf5f465dd0baba0947e523fbe7b7f5327134f753409ecbd21b26d9982fe81b",
    },
    # an AMD EPYC (AVX2, FMA3, no AVX-512), 2026-12-17, the same code
    "x86-64-v3": {
        "strong": "80c106ece3088dbbdb67a82fe463420155b59e596d8950a635ba2e56193f8278",
        "weak": "d8c21a5e4d6a72d35008fa9747a385d63851540fc6925766f509c4463cc60891",
    },
    # the same machine with NPY_DISABLE_CPU_FEATURES="AVX2 FMA3 X86_V3 AVX512F AVX512_SKX X86_V4
    # AVX512_ICL AVX512_SPR" (numpy's SSE baseline loops)
    "baseline": {
        "strong": "cff9dde1c95c99aa21e9924d8c4b40e2ca9f1e9850fe9229e77e6fca9a26aa7e",
        "weak": "2842c8b8ede5fab30734797d1b307409c8004a9c5ad96d933485e654da476752",
    },
}


def numpy_simd_level() -> str:
    """The numpy SIMD level whose float64 loops this process runs (a key of PINNED)."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    # numpy 2.4 dispatches on the x86-64 micro-architecture levels (AVX2 alone stays True under
    # NPY_DISABLE_CPU_FEATURES, X86_V3 does not)
    if features.get("X86_V4"):
        return "x86-64-v4"
    if features.get("X86_V3"):
        return "x86-64-v3"
    return "baseline"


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
    level = numpy_simd_level()
    assert segment_digest(seg) == PINNED[level][profile], f"numpy SIMD level {level}"
