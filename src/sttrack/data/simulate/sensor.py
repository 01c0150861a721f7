"""Lidar visibility and point counts from range, size and bird's-eye-view occlusion (numba).

Each frame, objects are visited in order of increasing range. An object covers the azimuth
interval spanned by its four BEV corners, rasterised into ``B`` azimuth bins. A closer object of
top height ``h_o`` at range ``r_o`` casts, seen from the sensor at height ``H``, a shadow whose
top at range ``r`` is ``z(r) = H + m r`` with slope ``m = (h_o - H) / r_o``; per bin we keep the
largest slope of the objects seen so far, which gives the exact union of the shadows. The visible
fraction of a target of height ``h_t`` in a bin is ``clip((h_t - max(z(r_t), 0)) / h_t, 0, 1)``;
its visibility is the mean over its bins, and the offset of the visible part's azimuth centroid
from the full interval's centroid tells the detector model which side is visible.

Point count (Poisson): ``lambda = coef * azimuth_width * h_t * visibility * reflectivity / r``,
i.e. proportional to the solid angle the visible surface subtends (columns x rows of a spinning
lidar), roughly 1500 points for a car side-on at 20 m and 100 at 75 m.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _visibility(x: np.ndarray, y: np.ndarray, length: np.ndarray, width: np.ndarray,
                height: np.ndarray, heading: np.ndarray, valid: np.ndarray, bins: int,
                sensor_h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
            # bb = b % bins, wrapped as it advances (one integer division per object, not per bin)
            b0 = b_lo % bins
            bb = b0
            for b in range(b_lo, b_hi + 1):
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
                bb += 1
                if bb == bins:
                    bb = 0
            vis[t, i] = total / nb
            if total > 1e-9:
                dtheta[t, i] = wsum / total - vsum / asum
            m = (h_t - sensor_h) / max(r_near, 0.5)
            bb = b0
            for _ in range(nb):
                if m > slope[bb]:
                    slope[bb] = m
                bb += 1
                if bb == bins:
                    bb = 0
    return vis, dtheta, width_rad


def visibility(boxes: np.ndarray, valid: np.ndarray, bins: int, sensor_height_m: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visible fraction of every object in every frame.

    Args:
        boxes: (T, A, 7) boxes in the vehicle frame of each frame (sizes constant per object).
        valid: (T, A) bool: the object exists and is within sensing range (occluders included).
        bins: azimuth bins of the raster.
        sensor_height_m: lidar height.

    Returns:
        (T, A) visibility in [0, 1], (T, A) azimuth offset (rad) of the visible part's centroid
        from the object's centroid, (T, A) azimuth width (rad) of the object.
    """
    return _visibility(np.ascontiguousarray(boxes[..., 0]), np.ascontiguousarray(boxes[..., 1]),
                       np.ascontiguousarray(boxes[0, :, 3]), np.ascontiguousarray(boxes[0, :, 4]),
                       np.ascontiguousarray(boxes[0, :, 5]), np.ascontiguousarray(boxes[..., 6]),
                       valid, bins, sensor_height_m)


def point_counts(rng: np.random.Generator, range_m: np.ndarray, width_rad: np.ndarray,
                 height_m: np.ndarray, vis: np.ndarray, reflectivity: np.ndarray,
                 coef: float) -> np.ndarray:
    """Poisson lidar point counts.

    Args:
        rng: random stream.
        range_m: (T, A) range.
        width_rad: (T, A) azimuth width.
        height_m: (A,) object heights.
        vis: (T, A) visibility.
        reflectivity: (A,) per-object multiplier.
        coef: density constant.

    Returns:
        (T, A) int32 points (0 where invisible).
    """
    lam = coef * width_rad * height_m[None, :] * vis * reflectivity[None, :] / np.maximum(range_m, 1.0)
    return rng.poisson(np.clip(lam, 0.0, 1e6)).astype(np.int32)
