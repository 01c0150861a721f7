"""The local quadratic fits' kernel tabulates its weights with the bits of computing them inline.

``labels._local_quadratic`` computes the tricube weight of each window offset and ``tau = j dt``
once instead of in the innermost loop. The reference is the kernel as it was before, verbatim;
both run on random tracks with gaps (windows cut by invalid frames and by the segment's ends) for
several window pairs.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from sttrack.data.simulate.labels import _local_quadratic


@numba.njit(cache=False)
def _reference_local_quadratic(xy: np.ndarray, valid: np.ndarray, dt: float, half_v: int,
                     half_a: int) -> tuple[np.ndarray, np.ndarray]:
    """``labels._local_quadratic`` before its weights were tabulated (commit 1812491)."""
    frames, n_obj = valid.shape
    vel = np.zeros((frames, n_obj, 2))
    acc = np.zeros((frames, n_obj, 2))
    half = max(half_v, half_a)
    m = np.zeros((2, 11))  # per window: s0..s4, rx0..rx2, ry0..ry2
    cnt = np.zeros(2, np.int64)
    for n in range(n_obj):
        for f in range(frames):
            if not valid[f, n]:
                continue
            m[:] = 0.0
            cnt[:] = 0
            for j in range(max(-half, -f), min(half, frames - 1 - f) + 1):
                g = f + j
                if not valid[g, n]:
                    continue
                tau = j * dt
                dx = xy[g, n, 0] - xy[f, n, 0]
                dy = xy[g, n, 1] - xy[f, n, 1]
                for k in range(2):
                    h = half_v if k == 0 else half_a
                    if abs(j) > h:
                        continue
                    u = abs(j) / (h + 1.0)
                    w = (1.0 - u * u * u) ** 3
                    wt = w * tau
                    wt2 = wt * tau
                    m[k, 0] += w
                    m[k, 1] += wt
                    m[k, 2] += wt2
                    m[k, 3] += wt2 * tau
                    m[k, 4] += wt2 * tau * tau
                    m[k, 5] += w * dx
                    m[k, 6] += wt * dx
                    m[k, 7] += wt2 * dx
                    m[k, 8] += w * dy
                    m[k, 9] += wt * dy
                    m[k, 10] += wt2 * dy
                    cnt[k] += 1
            for k in range(2):
                s0, s1, s2, s3, s4 = m[k, 0], m[k, 1], m[k, 2], m[k, 3], m[k, 4]
                if cnt[k] >= 3:
                    # inverse of the symmetric normal matrix [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]]
                    c00 = s2 * s4 - s3 * s3
                    c01 = s2 * s3 - s1 * s4
                    c02 = s1 * s3 - s2 * s2
                    c11 = s0 * s4 - s2 * s2
                    c12 = s1 * s2 - s0 * s3
                    c22 = s0 * s2 - s1 * s1
                    det = s0 * c00 + s1 * c01 + s2 * c02
                    for d in range(2):
                        r0, r1, r2 = m[k, 5 + 3 * d], m[k, 6 + 3 * d], m[k, 7 + 3 * d]
                        if k == 0:
                            vel[f, n, d] = (c01 * r0 + c11 * r1 + c12 * r2) / det
                        else:
                            acc[f, n, d] = 2.0 * (c02 * r0 + c12 * r1 + c22 * r2) / det
                elif cnt[k] == 2 and k == 0:
                    det = s0 * s2 - s1 * s1
                    for d in range(2):
                        vel[f, n, d] = (s0 * m[k, 6 + 3 * d] - s1 * m[k, 5 + 3 * d]) / det
    return vel, acc



@pytest.mark.parametrize(("half_v", "half_a"), [(1, 1), (3, 5), (5, 3), (2, 9)])
def test_local_quadratic_is_the_inline_weight_reference(half_v, half_a):
    rng = np.random.default_rng(10 * half_v + half_a)
    frames, n = 80, 40
    xy = np.cumsum(rng.normal(0.0, 1.5, (frames, n, 2)), axis=0) + rng.uniform(-500, 500, (n, 2))
    valid = rng.uniform(size=(frames, n)) < 0.8
    valid[:, :3] = True  # whole tracks too
    for dt in (0.1, 0.05):
        got = _local_quadratic(xy, valid, dt, half_v, half_a)
        want = _reference_local_quadratic(xy, valid, dt, half_v, half_a)
        for a, b in zip(got, want, strict=True):
            assert a.tobytes() == b.tobytes()
        assert np.abs(want[1]).sum() > 0
