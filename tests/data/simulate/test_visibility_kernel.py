"""The occlusion raster's bin loops wrap the bin index as they advance, with the bits of ``b % bins``.

``sensor._visibility`` walks an object's azimuth bins with an index that wraps at ``bins`` instead
of one integer modulo per bin. The reference below is the kernel as it was before (commit
1812491), bins by ``b % bins``; both run on random frames with objects across the -pi / +pi seam
(bins below 0 and at or above ``bins``), next to the sensor, and occluding each other.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from sttrack.data.simulate import sensor


@numba.njit(cache=False)
def _reference_visibility(x, y, length, width, height, heading, valid, bins, sensor_h):
    frames, n = x.shape
    vis = np.zeros((frames, n))
    dtheta = np.zeros((frames, n))
    width_rad = np.zeros((frames, n))
    bw = 2.0 * math.pi / bins
    slope = np.empty(bins)
    rng_ = np.empty(n)
    for t in range(frames):
        slope[:] = -1e9
        for i in range(n):
            rng_[i] = math.sqrt(x[t, i] ** 2 + y[t, i] ** 2) if valid[t, i] else 1e18
        order = np.argsort(rng_)
        for oi in range(n):
            i = order[oi]
            if not valid[t, i]:
                break
            r = rng_[i]
            if r < 0.5:
                continue
            theta_c = math.atan2(y[t, i], x[t, i])
            c, s = math.cos(heading[t, i]), math.sin(heading[t, i])
            lo = 1e9
            hi = -1e9
            r_near = r
            for cx in (-0.5, 0.5):
                for cy in (-0.5, 0.5):
                    px = x[t, i] + c * cx * length[i] - s * cy * width[i]
                    py = y[t, i] + s * cx * length[i] + c * cy * width[i]
                    d = math.atan2(py, px) - theta_c
                    d = (d + math.pi) % (2.0 * math.pi) - math.pi
                    lo = min(lo, d)
                    hi = max(hi, d)
                    r_near = min(r_near, math.sqrt(px * px + py * py))
            a_lo = theta_c + lo
            a_hi = theta_c + hi
            width_rad[t, i] = a_hi - a_lo
            b_lo = int(math.floor((a_lo + math.pi) / bw))
            b_hi = int(math.floor((a_hi + math.pi) / bw))
            h_t = height[i]
            total = 0.0
            wsum = 0.0
            asum = 0.0
            vsum = 0.0
            nb = b_hi - b_lo + 1
            for b in range(b_lo, b_hi + 1):
                bb = b % bins
                z = sensor_h + slope[bb] * r
                if z < 0.0:
                    z = 0.0
                f = (h_t - z) / h_t
                if f < 0.0:
                    f = 0.0
                elif f > 1.0:
                    f = 1.0
                ang = (b + 0.5) * bw - math.pi
                total += f
                wsum += f * ang
                vsum += ang
                asum += 1.0
            vis[t, i] = total / nb
            if total > 1e-9:
                dtheta[t, i] = wsum / total - vsum / asum
            m = (h_t - sensor_h) / max(r_near, 0.5)
            for b in range(b_lo, b_hi + 1):
                bb = b % bins
                if m > slope[bb]:
                    slope[bb] = m
    return vis, dtheta, width_rad


def _scene(rng: np.random.Generator, frames: int, n: int) -> list:
    r = rng.uniform(0.2, 80.0, (frames, n))
    # a third of the objects behind the sensor, straddling the seam at +-pi
    az = np.where(rng.uniform(size=(frames, n)) < 0.35, np.pi + rng.normal(0.0, 0.05, (frames, n)),
                  rng.uniform(-np.pi, np.pi, (frames, n)))
    x, y = r * np.cos(az), r * np.sin(az)
    y[rng.uniform(size=(frames, n)) < 0.05] = 0.0  # exactly on the seam line (x < 0 there)
    length = rng.uniform(0.4, 16.0, n)
    width = rng.uniform(0.4, 3.0, n)
    height = rng.uniform(0.8, 4.0, n)
    heading = rng.uniform(-np.pi, np.pi, (frames, n))
    valid = rng.uniform(size=(frames, n)) < 0.8
    return [x, y, length, width, height, heading, valid]


@pytest.mark.parametrize("bins", [16, 361, 1440])
def test_visibility_kernel_is_the_modulo_reference(bins):
    rng = np.random.default_rng(bins)
    args = _scene(rng, 30, 60)
    got = sensor._visibility(*args, bins, 1.9)
    want = _reference_visibility(*args, bins, 1.9)
    for a, b in zip(got, want, strict=True):
        assert a.tobytes() == b.tobytes()
    vis = want[0]
    assert ((vis > 0) & (vis < 1)).sum() > 100  # objects partly occluded by others

