"""The simulator's fast paths give the same bits as the plain numpy / scipy operations they replace.

The shipped checkpoint was trained on a split simulated by this code, so a faster kernel must not
move a single bit (see ``test_pinned_output.py``, which pins whole segments). These tests pin each
fast path to its reference on many random inputs, so a drift shows where it comes from.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from sttrack.data.simulate import agents, core, world
from sttrack.data.simulate.detector import _ar1_filter, _observe


def _curve_bytes(c: world.Curve) -> bytes:
    return b"".join(np.ascontiguousarray(getattr(c, f)).tobytes()
                    for f in ("x", "y", "h", "k", "length", "flag"))


def _random_polyline(rng: np.random.Generator) -> np.ndarray:
    m = int(rng.integers(2, 10))
    return np.cumsum(rng.normal(0.0, 12.0, (m, 2)), axis=0) + rng.uniform(-400.0, 400.0, 2)


@pytest.mark.parametrize("rho_frames", [1.0, 5.0, 30.0, 200.0], ids=lambda t: f"tau={t:g}")
def test_ar1_filter_is_scipy_lfilter_bit_for_bit(rho_frames):
    rng = np.random.default_rng(int(rho_frames))
    rho = float(np.exp(-1.0 / rho_frames))
    for frames, n in ((1, 5), (200, 613), (37, 1)):
        eps = rng.standard_normal((frames, n))
        zi = rho * rng.standard_normal((1, n))
        ref, _ = lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], eps, axis=0, zi=zi)
        got = _ar1_filter(eps, zi.reshape(-1), float(np.sqrt(1.0 - rho * rho)), rho)
        assert got.tobytes() == ref.tobytes()


def test_batched_polylines_equal_one_by_one():
    rng = np.random.default_rng(11)
    polys = [_random_polyline(rng) for _ in range(60)]
    flags = [rng.integers(0, 2, len(p) - 1).astype(np.int8) for p in polys]
    off = np.concatenate([[0], np.cumsum([len(p) for p in polys])])
    curves, vertex_s = world.rounded_polylines(np.concatenate(polys), off, 0.9,
                                               segment_flags=np.concatenate(flags))
    for q, (pts, f) in enumerate(zip(polys, flags, strict=True)):
        one, vs = world.rounded_polyline(pts, 0.9, segment_flags=f)
        assert _curve_bytes(curves[q]) == _curve_bytes(one)
        assert vertex_s[off[q]:off[q + 1]].tobytes() == vs.tobytes()
        assert curves[q].total == one.total


def test_chain_pieces_is_from_pieces_arithmetic():
    rng = np.random.default_rng(12)
    n = 40
    counts = rng.integers(1, 9, n)
    off = np.concatenate([[0], np.cumsum(counts)])
    k = rng.normal(0.0, 0.05, off[-1]) * (rng.uniform(size=off[-1]) < 0.6)
    length = rng.uniform(0.0, 30.0, off[-1])
    x0, y0, h0 = rng.uniform(-100.0, 100.0, (3, n))
    curves = world.chain_pieces(x0, y0, h0, k, length, np.zeros(off[-1], np.int8), off)
    for q in range(n):
        a, b = off[q], off[q + 1]
        # the reference: Curve.from_pieces' numpy formulas, one curve alone
        h = h0[q] + np.concatenate([[0.0], np.cumsum(k[a:b] * length[a:b])[:-1]])
        chord = length[a:b] * world._sinc(0.5 * k[a:b] * length[a:b])
        hm = h + 0.5 * k[a:b] * length[a:b]
        x = x0[q] + np.concatenate([[0.0], np.cumsum(chord * np.cos(hm))[:-1]])
        y = y0[q] + np.concatenate([[0.0], np.cumsum(chord * np.sin(hm))[:-1]])
        assert (curves[q].h.tobytes(), curves[q].x.tobytes(), curves[q].y.tobytes()) == (
            h.tobytes(), x.tobytes(), y.tobytes())


def test_poses_on_curves_equal_pose_at():
    rng = np.random.default_rng(13)
    curves = [world.rounded_polyline(_random_polyline(rng))[0].extended() for _ in range(12)]
    which = rng.integers(0, len(curves), 30)
    s = rng.uniform(-5.0, 150.0, (30, 17))
    for r in range(10):  # exactly on piece boundaries (a piece starts there), and far beyond
        st = curves[which[r]].starts
        s[r, :min(len(st), 16)] = st[:16]
        s[r, 16] = 1e6
    x, y, h = world.poses_on_curves(curves, which, s)
    for r in range(len(which)):
        rx, ry, rh = curves[which[r]].pose_at(s[r])
        assert (x[r].tobytes(), y[r].tobytes(), h[r].tobytes()) == (
            rx.tobytes(), ry.tobytes(), rh.tobytes())


def test_traffic_tables_equal_per_curve_poses():
    rng = np.random.default_rng(14)
    curves = [world.rounded_polyline(_random_polyline(rng))[0].extended() for _ in range(8)]
    tab_x, tab_y, tab_h, off = agents._tables(curves)
    for q, c in enumerate(curves):
        s = np.arange(0.0, float(c.length[:-1].sum()) + 2.0, 2.0)
        x, y, h = c.pose_at(s)
        assert tab_x[off[q]:off[q + 1]].tobytes() == x.tobytes()
        assert tab_y[off[q]:off[q + 1]].tobytes() == y.tobytes()
        assert tab_h[off[q]:off[q + 1]].tobytes() == np.unwrap(h).tobytes()


def test_core_kernels_equal_their_numpy_expressions():
    rng = np.random.default_rng(15)
    xy = rng.uniform(-300.0, 300.0, (50, 24, 2))
    ref = ((xy[:, :, None, :] - xy[0][None, None, :, :]) ** 2).sum(-1).min(axis=(1, 2))
    got = core._min_dist2(np.ascontiguousarray(xy[..., 0]), np.ascontiguousarray(xy[..., 1]),
                          xy[0, :, 0].copy(), xy[0, :, 1].copy())
    assert got.tobytes() == ref.tobytes()
    state = rng.uniform(-200.0, 200.0, (1, 70, 2)) + rng.normal(0.0, 3.0, (40, 70, 2))
    ego = rng.uniform(-20.0, 20.0, (40, 2))
    want = (np.abs(state - ego[:, None, :]) <= 83.0).all(axis=2).any(axis=0)
    assert 0 < want.sum() < len(want)
    got_near = core._comes_near(state[..., 0], state[..., 1], ego[:, 0].copy(), ego[:, 1].copy(),
                                83.0)
    np.testing.assert_array_equal(got_near, want)


def test_observe_is_the_numpy_expression():
    rng = np.random.default_rng(16)
    latent = rng.standard_normal((9, 32))
    obj = rng.integers(0, 9, 500)
    sigma = rng.uniform(0.0, 1.0, 500)
    z = rng.standard_normal((500, 32))
    ref = latent[obj] + sigma[:, None] * z / np.sqrt(32)
    assert _observe(latent, obj, sigma, z, float(np.sqrt(32))).tobytes() == ref.tobytes()
