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
    # the calibrated detector profiles and cyclist braking of 2026-12-17 (session 6), on an AMD
    # EPYC (AVX2, FMA3, no AVX-512)
    "x86-64-v3": {
        "strong": "86d252a4c329f5ee6480561e7ee2cecb719bd42aa9bd39e152dfb3f810517cb2",
        "weak": "a0b604a999ddfa0df925827616d9fb5e7eca52a2f1de429f5a67469dd13c1538",
    },
    # the same machine with NPY_DISABLE_CPU_FEATURES="AVX2 FMA3 X86_V3 AVX512F AVX512_SKX X86_V4
    # AVX512_ICL AVX512_SPR" (numpy's SSE baseline loops)
    "baseline": {
        "strong": "a5937818c3b2cf3dd7cb99aa64befd1f3aaa84db66d10c857456c999fbeb96bb",
        "weak": "c503d8a5b2d45cd461972a0636e78ac3c2c1ef790de1988e0bdcfecd88f574c0",
    },
}
"""Digests per numpy SIMD level. x86-64-v4 (AVX-512) is not pinned for this world: no machine of
that level was at hand when it changed (the previous world's v4 digests are in git history, commit
d396e85); pin it from such a machine with ``python -m tests.data.simulate.test_pinned_output``."""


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
    if level not in PINNED:
        pytest.skip(f"no digest pinned for numpy SIMD level {level} (see PINNED)")
    assert segment_digest(seg) == PINNED[level][profile], f"numpy SIMD level {level}"


if __name__ == "__main__":  # prints this machine's digests, for pinning its level
    for name in ("strong", "weak"):
        segment = simulate_segment("sim-s1000-0000", scene_seed(1000, 0),
                                   SimConfig.for_profile(name, frames=200))
        print(numpy_simd_level(), name, segment_digest(segment))
