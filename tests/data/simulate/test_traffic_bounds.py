"""The traffic kernel's shortcuts decide only where the exact test would decide the same.

``agents._simulate_vehicles`` skips the exact lateral test of a leader candidate (the path lookup
with its cosine and sine) when ``_beside_path``'s trigonometry-free bound already puts the
candidate beside the path, and the exact heading cosine when the unit-heading product is clearly
above the threshold. The kernel's output is pinned whole by ``test_pinned_output.py``; these
tests check each shortcut against the exact expression on random curved tables, with the
candidates concentrated around the decision thresholds.
"""

from __future__ import annotations

import math

import numpy as np

from sttrack.data.simulate import agents


def _random_table(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """A centre-line table every 2 m with sharp, varying curvature (radius down to ~6 m)."""
    dh = rng.normal(0.0, 0.12, n) * (rng.uniform(size=n) < 0.7)
    dh[rng.uniform(size=n) < 0.05] = 0.33  # 2 m of a 6 m radius
    h = np.cumsum(dh) + rng.uniform(-40.0, 40.0)
    x = np.concatenate([[0.0], np.cumsum(2.0 * np.cos(h[:-1]))]) + rng.uniform(-500, 500)
    y = np.concatenate([[0.0], np.cumsum(2.0 * np.sin(h[:-1]))]) + rng.uniform(-500, 500)
    return x, y, h


def test_beside_path_is_true_only_where_the_exact_offset_exceeds_lat():
    rng = np.random.default_rng(31)
    decided = undecided = close = 0
    for _ in range(40):
        tn = int(rng.integers(2, 80))
        x, y, h = _random_table(rng, tn)
        tab_c, tab_s = np.cos(h), np.sin(h)
        tab_dh = np.zeros(tn)
        tab_dh[:-1] = np.abs(np.diff(h))
        for _ in range(400):
            s = rng.uniform(-5.0, 2.0 * tn + 10.0)
            dist = rng.uniform(0.0, 90.0)
            d0 = rng.choice([0.0, rng.uniform(-4, 4)])
            dd = rng.choice([0.0, rng.uniform(-4, 4)])
            s_c, len_c = rng.uniform(-20, 2 * tn), rng.uniform(5.0, 40.0)
            lat = rng.uniform(0.5, 3.0)
            # a world point beside the path point at s + dist, the offset around lat
            px, py, ph = agents._table_xy(x, y, h, 0, tn, s + dist)
            off = rng.choice([-1.0, 1.0]) * (lat + rng.normal(0.0, 0.6)) + rng.normal(0.0, 3.0) * (
                rng.uniform() < 0.3)
            along = rng.normal(0.0, 2.0)
            wx = px + along * math.cos(ph) - off * math.sin(ph)
            wy = py + along * math.sin(ph) + off * math.cos(ph)
            _, dy, _ = agents._along_path(x, y, h, 0, tn, s, d0, dd, s_c, len_c, dist, wx, wy)
            got = agents._beside_path(x, y, tab_c, tab_s, tab_dh, 0, tn, s + dist, d0, dd, s_c,
                                      len_c, wx, wy, lat)
            if got:
                assert abs(dy) > lat, (abs(dy), lat)
                decided += 1
            else:
                undecided += 1
                close += abs(dy) > lat
    # the bound decides most rejections, and some rejections near the threshold are left to
    # the exact test (the bound is conservative, not exact)
    assert decided > 3000 and close > 300 and undecided > decided / 3


def test_unit_heading_cosine_is_within_the_guard_of_the_exact_cosine():
    rng = np.random.default_rng(32)
    a = rng.uniform(-100.0, 100.0, 200000)
    # pairs around cos(a - b) = 0.2, the kernel's threshold
    b = a - np.arccos(0.2) * rng.choice([-1.0, 1.0], len(a)) + rng.normal(0.0, 1e-6, len(a))
    b += 2 * np.pi * rng.integers(-10, 10, len(a))
    approx = np.cos(b) * np.cos(a) + np.sin(b) * np.sin(a)
    exact = np.cos(b - a)
    assert np.abs(approx - exact).max() < agents._COS_GUARD / 1000
    # where the product clears the guard, the exact cosine is above the threshold too
    above = approx >= 0.2 + agents._COS_GUARD
    assert above.sum() > 1000 and (exact[above] >= 0.2).all()


def test_unwrap_segments_is_np_unwrap_of_each_segment():
    rng = np.random.default_rng(33)
    counts = rng.integers(1, 40, 60)
    counts[:3] = 1  # single-station tables
    off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    # wrapped headings: smooth, then folded into [-pi, pi), with jumps of exactly pi
    h = np.cumsum(rng.normal(0.0, 0.8, off[-1]))
    h = np.mod(h + np.pi, 2 * np.pi) - np.pi
    h[rng.uniform(size=len(h)) < 0.05] = np.pi
    h[rng.uniform(size=len(h)) < 0.05] = -np.pi
    # differences of exactly +-pi (numpy's boundary case): pairs (0, pi) and (0, -pi)
    for i in rng.choice(len(h) - 1, 40, replace=False):
        h[i], h[i + 1] = 0.0, rng.choice([np.pi, -np.pi])
    want = np.concatenate([np.unwrap(h[off[q]:off[q + 1]]) for q in range(len(counts))])
    got = agents._unwrap_segments(h, off)
    assert got.tobytes() == want.tobytes()
    assert (got != h).sum() > 100  # the corrections are exercised
