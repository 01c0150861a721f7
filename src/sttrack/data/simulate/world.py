"""The procedural road map of a simulated segment and the initial placement of its agents (DESIGN §6).

Geometry: every path of the world (road centre lines, lanes, turn connectors, sidewalks, the
walks of pedestrians) is a :class:`Curve`, a chain of pieces of constant curvature ``k`` (straight
lines when ``k = 0``, circular arcs otherwise). Corners of polylines are rounded by *transitions*:
the curvature ramps up, stays, and ramps down in :data:`TRANSITION_SHAPE` steps (a clothoid-arc-
clothoid approximated by seven constant-curvature pieces), so headings are continuous and the
curvature changes in small steps (curvature continuity up to the ramp's step). The offset of a
piece by ``y`` to its left is again a piece, of curvature ``k / (1 - k y)`` and length
``L (1 - k y)``, so lanes, parking lanes and sidewalks are exact parallels of the centre lines.

Map (map frame, metres, no special orientation): one junction at the origin with three legs (a
T-junction) or four legs leaving at random angles; each leg is a two-way road with ``lanes`` lanes
per direction (right-hand traffic), a parking lane along both curbs and sidewalks beyond them. A
leg runs straight for 25-45 m from the junction, then bends (transitions of radius >=
``road_radius_min_m``) at random. Crosswalks cross every leg at its junction edge; stop lines sit
1 m before them. Two signal groups (legs 0/2 and 1/3, or the T's through road and its stem)
alternate green / yellow / all-red. Parking lots with perpendicular or angled bays stand behind
some sidewalks; driveways are gaps in the curb parking.

Agents move by arc length ``s(t)`` along a curve with a smooth lateral offset ``d(s)`` (lane
changes, pulling out of a parking spot, a cyclist's offset in its lane, a pedestrian beside a
group member). With ``T``/``N`` the unit tangent/normal of the curve at ``s``, ``kappa`` its
curvature and ``g = 1 - kappa d`` the position is ``P(s) + d N`` and

``v = s' W``, ``W = g T + d_s N``,
``a = s'' W + s'^2 (-2 kappa d_s T + (kappa g + d_ss) N)``,

the exact first and second time derivatives (see :func:`agents.pose`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numba
import numpy as np

from sttrack.data.simulate.config import SimConfig
from sttrack.errors import InputError

FAR = 1.0e9
"""Length of the unbounded last piece of vehicle paths (and 'no stop line' marker)."""

KIND_CAR, KIND_CYCLIST = 0, 1

TRANSITION_SHAPE = np.array([1.0, 2.0, 3.0, 3.0, 3.0, 2.0, 1.0]) / 3.0
"""Relative curvature of the equal-length pieces of a corner transition."""

STOP_BACK_M = 5.0
"""Distance of the stop line before a leg's junction edge (the crosswalk lies in between)."""

CROSSWALK_M = 2.25
"""Station of the crosswalk centre line past a leg's junction edge."""

LEG_LENGTH_M = 520.0
NEAR_FILL_M = 150.0
LEFT_PHASE_S = 6.0
UPSTREAM_SPACING_FACTOR = 2.5
ROAD_RADIUS_MIN_M = 35.0
PED_REACH_M = 330.0


# --- curves ------------------------------------------------------------------------------------

def _sinc(u: np.ndarray) -> np.ndarray:
    small = np.abs(u) < 1e-6
    safe = np.where(small, 1.0, u)
    return np.where(small, 1.0 - u * u / 6.0, np.sin(safe) / safe)


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """``rng.uniform(lo, hi)`` for scalar bounds, bit for bit and the same draw.

    numpy computes ``lo + (hi - lo) * next_double`` and ``rng.random()`` is that ``next_double``;
    one call of ``random`` costs a quarter of one of ``uniform``. Pinned by
    ``tests/data/simulate/test_world_scalars.py``.
    """
    if not hi - lo >= 0.0:
        raise ValueError("high - low < 0")  # as rng.uniform does
    return lo + (hi - lo) * rng.random()


def _clip(x: float, lo: float, hi: float) -> float:
    """``float(np.clip(x, lo, hi))`` of a float (a bound only beyond it; NaN stays NaN)."""
    y = lo if x < lo else x
    return hi if y > hi else y


def _linspace(start: float, stop: float, num: int) -> np.ndarray:
    """``np.linspace(start, stop, num)`` of floats, num >= 2: numpy's operations, fewer calls."""
    y = np.arange(0, num, dtype=np.float64)
    step = (stop - start) / (num - 1)
    if step == 0:
        y /= num - 1
        y *= stop - start
    else:
        y *= step
    y += start
    y[-1] = stop
    return y


def advance(x: np.ndarray, y: np.ndarray, h: np.ndarray, k: np.ndarray, ds: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose after arc length ``ds`` on pieces of curvature ``k`` starting at ``(x, y, h)``."""
    chord = ds * _sinc(0.5 * k * ds)
    hm = h + 0.5 * k * ds
    return x + chord * np.cos(hm), y + chord * np.sin(hm), h + k * ds


@numba.njit(cache=True)
def _segment_cumsum(values: np.ndarray, offsets: np.ndarray, exclusive: bool) -> np.ndarray:
    """Cumulative sums restarting at every segment ``offsets[c]:offsets[c + 1]``.

    The sums run in order, as ``np.cumsum`` of each segment alone does (bit for bit);
    ``exclusive`` shifts them by one (``[0, v0, v0 + v1, ...]``).
    """
    out = np.empty_like(values)
    for c in range(len(offsets) - 1):
        acc = 0.0
        for i in range(offsets[c], offsets[c + 1]):
            if exclusive:
                out[i] = acc if i > offsets[c] else 0.0
                acc = acc + values[i] if i > offsets[c] else values[i]
            else:
                acc = acc + values[i] if i > offsets[c] else values[i]
                out[i] = acc
    return out


@numba.njit(cache=True)
def _poses_on_pieces(starts: np.ndarray, x: np.ndarray, y: np.ndarray, h: np.ndarray,
                     k: np.ndarray, lo: np.ndarray, hi: np.ndarray, s: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`Curve.pose_at` of many curves at once, bit for bit.

    Row ``r`` of ``s`` (R, S) lies on the curve whose pieces are ``lo[r]:hi[r]`` of the flat
    piece arrays; the piece is found as ``searchsorted(starts, s, "right") - 1`` (clipped) and
    :func:`advance` is applied with the same operations.
    """
    rows, cols = s.shape
    ox = np.empty((rows, cols))
    oy = np.empty((rows, cols))
    oh = np.empty((rows, cols))
    for r in range(rows):
        a, b = lo[r], hi[r]
        for c in range(cols):
            sv = s[r, c]
            left, right = a, b
            while left < right:
                mid = (left + right) // 2
                if starts[mid] <= sv:
                    left = mid + 1
                else:
                    right = mid
            j = min(max(left - 1, a), b - 1)
            ds = sv - starts[j]
            u = 0.5 * k[j] * ds
            sinc = 1.0 - u * u / 6.0 if abs(u) < 1e-6 else math.sin(u) / u
            chord = ds * sinc
            hm = h[j] + 0.5 * k[j] * ds
            ox[r, c] = x[j] + chord * math.cos(hm)
            oy[r, c] = y[j] + chord * math.sin(hm)
            oh[r, c] = h[j] + k[j] * ds
    return ox, oy, oh


def poses_on_curves(curves: list[Curve], curve: np.ndarray, s: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and headings of rows of arc lengths on curves, bit for bit :meth:`Curve.pose_at`.

    Args:
        curves: the curves.
        curve: (R,) index into ``curves`` of each row.
        s: (R, S) arc lengths.

    Returns:
        (R, S) x, y and heading.
    """
    starts = np.concatenate([c.starts for c in curves])
    cat = Curve.concat(curves)
    off = np.concatenate([[0], np.cumsum([len(c.k) for c in curves])]).astype(np.int64)
    curve = np.asarray(curve, np.int64)
    return _poses_on_pieces(starts, cat.x, cat.y, cat.h, cat.k, off[curve], off[curve + 1],
                            np.ascontiguousarray(s, np.float64))


def chain_pieces(x0: np.ndarray, y0: np.ndarray, h0: np.ndarray, k: np.ndarray,
                 length: np.ndarray, flag: np.ndarray, offsets: np.ndarray) -> list[Curve]:
    """:meth:`Curve.from_pieces` of C curves at once (the same arithmetic, element for element).

    Pinned bit for bit to ``from_pieces`` by ``tests/data/simulate/test_fast_paths.py``.

    Args:
        x0: (C,) start x of each curve.
        y0: (C,) start y.
        h0: (C,) start heading.
        k: (Q,) curvature of the pieces of all curves, curve ``c`` holding
            ``offsets[c]:offsets[c + 1]``.
        length: (Q,) their lengths.
        flag: (Q,) int8 their flags.
        offsets: (C + 1,) int.
    """
    offsets = np.asarray(offsets, np.int64)
    counts = np.diff(offsets)
    kl = k * length
    h = np.repeat(h0, counts) + _segment_cumsum(kl, offsets, True)
    chord = length * _sinc(0.5 * k * length)
    hm = h + 0.5 * k * length
    x = np.repeat(x0, counts) + _segment_cumsum(chord * np.cos(hm), offsets, True)
    y = np.repeat(y0, counts) + _segment_cumsum(chord * np.sin(hm), offsets, True)
    return [Curve(x[a:b].copy(), y[a:b].copy(), h[a:b].copy(), k[a:b].copy(),
                  length[a:b].copy(), flag[a:b].copy())
            for a, b in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True)]


@dataclasses.dataclass(frozen=True)
class Curve:
    """A chain of P constant-curvature pieces.

    Attributes:
        x, y, h: (P,) map-frame start pose of each piece.
        k: (P,) signed curvature (left positive, 1/m).
        length: (P,) arc length of each piece.
        flag: (P,) int8 marker (1: the piece crosses a roadway; pedestrians only).
    """

    x: np.ndarray
    y: np.ndarray
    h: np.ndarray
    k: np.ndarray
    length: np.ndarray
    flag: np.ndarray

    @staticmethod
    def from_pieces(x0: float, y0: float, h0: float, k: np.ndarray, length: np.ndarray,
                    flag: np.ndarray | None = None) -> Curve:
        """Chains pieces of curvature ``k`` and ``length`` from the pose ``(x0, y0, h0)``."""
        k = np.asarray(k, float)
        length = np.asarray(length, float)
        h = h0 + np.concatenate([[0.0], np.cumsum(k * length)[:-1]])
        chord = length * _sinc(0.5 * k * length)
        hm = h + 0.5 * k * length
        x = x0 + np.concatenate([[0.0], np.cumsum(chord * np.cos(hm))[:-1]])
        y = y0 + np.concatenate([[0.0], np.cumsum(chord * np.sin(hm))[:-1]])
        f = np.zeros(len(k), np.int8) if flag is None else np.asarray(flag, np.int8)
        return Curve(x, y, h, k, length, f)

    @property
    def total(self) -> float:
        """Total arc length."""
        return float(self.length.sum())

    @functools.cached_property
    def starts(self) -> np.ndarray:
        """(P,) arc length at the start of each piece (computed once: curves are immutable)."""
        return np.concatenate([[0.0], np.cumsum(self.length)[:-1]])

    def end_pose(self) -> tuple[float, float, float]:
        """Pose at the end of the last piece."""
        x, y, h = advance(self.x[-1:], self.y[-1:], self.h[-1:], self.k[-1:], self.length[-1:])
        return float(x[0]), float(y[0]), float(h[0])

    def pose_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions and headings at arc lengths ``s`` (the last piece extends beyond the end)."""
        s = np.asarray(s, float)
        j = np.clip(np.searchsorted(self.starts, s, side="right") - 1, 0, len(self.k) - 1)
        return advance(self.x[j], self.y[j], self.h[j], self.k[j], s - self.starts[j])

    def offset(self, lateral_m: float) -> Curve:
        """The parallel curve ``lateral_m`` to the left (negative: right).

        Raises:
            ValueError: when the offset crosses a centre of curvature.
        """
        g = 1.0 - self.k * lateral_m
        if np.any(g <= 0.05):
            raise ValueError("offset beyond a centre of curvature")
        return Curve(self.x - lateral_m * np.sin(self.h), self.y + lateral_m * np.cos(self.h),
                     self.h.copy(), self.k / g, self.length * g, self.flag.copy())

    def reversed(self) -> Curve:
        """The same curve driven the other way."""
        xe, ye, he = advance(self.x, self.y, self.h, self.k, self.length)
        return Curve(xe[::-1].copy(), ye[::-1].copy(), he[::-1] + np.pi, -self.k[::-1],
                     self.length[::-1].copy(), self.flag[::-1].copy())

    def trim(self, lo: float, hi: float) -> Curve:
        """The part between arc lengths ``lo`` and ``hi``."""
        st = self.starts
        end = st + self.length
        keep = (end > lo + 1e-9) & (st < hi - 1e-9)
        idx = np.flatnonzero(keep)
        x, y, h = self.x[idx].copy(), self.y[idx].copy(), self.h[idx].copy()
        k, length = self.k[idx].copy(), self.length[idx].copy()
        cut = max(0.0, lo - st[idx[0]])
        if cut > 0:
            x[:1], y[:1], h[:1] = advance(x[:1], y[:1], h[:1], k[:1], np.array([cut]))
            length[0] -= cut
        length[-1] = min(length[-1], hi - max(lo, st[idx[-1]]))
        return Curve(x, y, h, k, length, self.flag[idx].copy())

    @staticmethod
    def concat(parts: list[Curve]) -> Curve:
        """Chains curves (each must start where the previous one ends)."""
        return Curve(*(np.concatenate([getattr(p, f.name) for p in parts])
                       for f in dataclasses.fields(Curve)))

    def extended(self, length_m: float = FAR) -> Curve:
        """The curve followed by a straight piece of ``length_m`` (vehicle paths never end)."""
        x, y, h = self.end_pose()
        tail = Curve(np.array([x]), np.array([y]), np.array([h]), np.zeros(1),
                     np.array([length_m]), np.zeros(1, np.int8))
        return Curve.concat([self, tail])

    def min_radius(self) -> float:
        """Smallest radius of curvature (inf for a straight chain)."""
        k = np.abs(self.k[self.length > 1e-9])
        return float(1.0 / k.max()) if len(k) and k.max() > 0 else float("inf")


def _transition_tangent_exact(delta: np.ndarray) -> np.ndarray:
    """Tangent length of a unit-length transition turning by ``delta`` (symmetric shape)."""
    kk = len(TRANSITION_SHAPE)
    kap = delta[:, None] * TRANSITION_SHAPE[None, :] / (TRANSITION_SHAPE.sum() / kk)
    ds = np.full_like(kap, 1.0 / kk)
    x = np.zeros(len(delta))
    y = np.zeros(len(delta))
    h = np.zeros(len(delta))
    for j in range(kk):
        x, y, h = advance(x, y, h, kap[:, j], ds[:, j])
    small = np.abs(delta) < 1e-9
    tan = np.tan(np.where(small, 1.0, delta))
    return np.where(small, 0.5, x - y / tan)


_TAU_GRID = np.linspace(-np.pi, np.pi, 4097)
_TAU_TABLE = _transition_tangent_exact(_TAU_GRID)


def _transition_tangent(delta: np.ndarray) -> np.ndarray:
    """:func:`_transition_tangent_exact` interpolated from a table.

    The transition's pieces are chained from its start pose, so a tangent that is off by the
    interpolation error (< 3e-5 of the transition's length for turns below 2.9 rad) only moves
    the corner's end by as much.
    """
    return np.interp(delta, _TAU_GRID, _TAU_TABLE)



def _piece_tables(seg: np.ndarray, tan_in: np.ndarray, tan_out: np.ndarray,
                  segment_flags: np.ndarray | None, trans_len: np.ndarray, delta: np.ndarray,
                  mean_shape: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat curvature, length and flag tables of rounded segments' pieces.

    Per segment: its straight part (its length less the tangent lengths at both ends), then the
    transition at its end vertex as ``len(TRANSITION_SHAPE)`` pieces.

    Args:
        seg: (S,) segment lengths.
        tan_in: (S,) tangent length at each segment's start vertex.
        tan_out: (S,) tangent length at each segment's end vertex.
        segment_flags: (S,) flags of the straight parts, or None (0).
        trans_len: (S,) transition length at each end vertex.
        delta: (S,) heading change at each end vertex.
        mean_shape: mean of ``TRANSITION_SHAPE``.

    Returns:
        (S * (1 + K),) curvatures, lengths and int8 flags, segment by segment.
    """
    kk = len(TRANSITION_SHAPE)
    n_seg = len(seg)
    k_tab = np.zeros((n_seg, 1 + kk))
    l_tab = np.zeros((n_seg, 1 + kk))
    f_tab = np.zeros((n_seg, 1 + kk), np.int8)
    l_tab[:, 0] = seg - tan_in - tan_out
    if segment_flags is not None:
        f_tab[:, 0] = segment_flags
    with np.errstate(divide="ignore", invalid="ignore"):
        k_peak = np.where(trans_len > 0, delta / (trans_len * mean_shape), 0.0)
    k_tab[:, 1:] = k_peak[:, None] * TRANSITION_SHAPE[None, :]
    l_tab[:, 1:] = (trans_len / kk)[:, None]
    return k_tab.ravel(), l_tab.ravel(), f_tab.ravel()

def rounded_polyline(points: np.ndarray, frac: float = 0.9, radius_max_m: float = FAR,
                     segment_flags: np.ndarray | None = None,
                     tangent_cap_m: np.ndarray | None = None) -> tuple[Curve, np.ndarray]:
    """A curve through ``points`` whose corners are rounded by transitions.

    Args:
        points: (M, 2) polyline vertices (M >= 2, no repeated points, no U-turns).
        frac: share of a segment's length that the corner transitions at its ends may use
            (halved for a segment with a rounded corner at both ends).
        radius_max_m: the tightest radius of a transition is at most this (smaller tangents).
        segment_flags: (M - 1,) flag of the straight part of each segment.
        tangent_cap_m: (M,) optional cap of each vertex's tangent length.

    Returns:
        The curve and (M,) arc length at each vertex (at the end of its transition; corners with
        no turn are exact).

    :func:`rounded_polylines` builds many at once with the same arithmetic (bit for bit, pinned by
    ``tests/data/simulate/test_fast_paths.py``).
    """
    p = np.asarray(points, float)
    e = np.diff(p, axis=0)
    seg = np.hypot(e[:, 0], e[:, 1])
    phi = np.arctan2(e[:, 1], e[:, 0])
    m = len(p)
    delta = np.zeros(m)
    delta[1:-1] = (phi[1:] - phi[:-1] + np.pi) % (2 * np.pi) - np.pi
    turning = np.abs(delta) > 1e-9
    share = np.where(turning[:-1] & turning[1:], 0.5 * frac, frac)  # per segment
    tan_len = np.zeros(m)
    tau = _transition_tangent(delta)
    mean_shape = TRANSITION_SHAPE.sum() / len(TRANSITION_SHAPE)
    if m > 2:
        cap = np.minimum(share[:-1] * seg[:-1], share[1:] * seg[1:])
        r_cap = radius_max_m * np.abs(delta[1:-1]) * tau[1:-1] / mean_shape
        tan_len[1:-1] = np.where(turning[1:-1], np.minimum(cap, r_cap), 0.0)
    if tangent_cap_m is not None:
        tan_len = np.minimum(tan_len, tangent_cap_m)
    trans_len = np.where(turning, tan_len / tau, 0.0)
    kk = len(TRANSITION_SHAPE)
    n_seg = m - 1
    end_v = np.arange(1, m)
    k_flat, l_flat, f_flat = _piece_tables(seg, tan_len[:-1], tan_len[1:], segment_flags,
                                           trans_len[end_v], delta[end_v], mean_shape)
    ends = np.cumsum(l_flat)
    vertex_s = np.concatenate([[0.0], ends.reshape(n_seg, 1 + kk)[:, -1]])
    keep = l_flat > 1e-9
    curve = Curve.from_pieces(p[0, 0], p[0, 1], phi[0], k_flat[keep], l_flat[keep], f_flat[keep])
    return curve, vertex_s


def rounded_polylines(points: np.ndarray, offsets: np.ndarray, frac: float = 0.9,
                      radius_max_m: float = FAR, segment_flags: np.ndarray | None = None,
                      tangent_cap_m: np.ndarray | None = None) -> tuple[list[Curve], np.ndarray]:
    """:func:`rounded_polyline` of C polylines at once (the same arithmetic, element for element).

    Args:
        points: (V, 2) the vertices of all polylines, polyline ``c`` holding
            ``offsets[c]:offsets[c + 1]`` (at least 2 each).
        offsets: (C + 1,) int.
        frac: as for :func:`rounded_polyline`.
        radius_max_m: as for :func:`rounded_polyline`.
        segment_flags: (V - C,) flags of the segments of all polylines, in order.
        tangent_cap_m: (V,) optional cap of each vertex's tangent length.

    Returns:
        The C curves and (V,) arc length at each vertex within its curve.
    """
    p = np.asarray(points, float)
    v_off = np.asarray(offsets, np.int64)
    n_poly = len(v_off) - 1
    m_v = np.diff(v_off)  # vertices per polyline
    # segments: polyline c holds seg_off[c]:seg_off[c + 1]; segment g starts at vertex g + c
    seg_off = v_off - np.arange(n_poly + 1)
    poly_of_seg = np.repeat(np.arange(n_poly), m_v - 1)
    start_v = np.arange(len(p) - n_poly) + poly_of_seg
    e = p[start_v + 1] - p[start_v]
    seg = np.hypot(e[:, 0], e[:, 1])
    phi = np.arctan2(e[:, 1], e[:, 0])
    # interior vertices (the corners): vertex g + c + 1 joins segments g and g + 1
    inner_seg = np.flatnonzero(np.diff(poly_of_seg) == 0)
    corner_v = start_v[inner_seg] + 1
    delta = np.zeros(len(p))
    delta[corner_v] = (phi[inner_seg + 1] - phi[inner_seg] + np.pi) % (2 * np.pi) - np.pi
    turning = np.abs(delta) > 1e-9
    share = np.where(turning[start_v] & turning[start_v + 1], 0.5 * frac, frac)  # per segment
    tan_len = np.zeros(len(p))
    tau = _transition_tangent(delta)
    mean_shape = TRANSITION_SHAPE.sum() / len(TRANSITION_SHAPE)
    if len(corner_v):
        cap = np.minimum(share[inner_seg] * seg[inner_seg], share[inner_seg + 1] * seg[inner_seg + 1])
        r_cap = radius_max_m * np.abs(delta[corner_v]) * tau[corner_v] / mean_shape
        tan_len[corner_v] = np.where(turning[corner_v], np.minimum(cap, r_cap), 0.0)
    if tangent_cap_m is not None:
        tan_len = np.minimum(tan_len, tangent_cap_m)
    trans_len = np.where(turning, tan_len / tau, 0.0)
    kk = len(TRANSITION_SHAPE)
    n_seg = len(seg)
    end_v = start_v + 1
    k_flat, l_flat, f_flat = _piece_tables(seg, tan_len[start_v], tan_len[end_v], segment_flags,
                                           trans_len[end_v], delta[end_v], mean_shape)
    ends = _segment_cumsum(l_flat, seg_off * (1 + kk), False)
    vertex_s = np.zeros(len(p))
    vertex_s[end_v] = ends.reshape(n_seg, 1 + kk)[:, -1]
    keep = l_flat > 1e-9
    kept_off = np.concatenate([[0], np.cumsum(keep)[seg_off[1:] * (1 + kk) - 1]]) if n_seg else \
        np.zeros(n_poly + 1, np.int64)
    first_seg = seg_off[:-1]
    curves = chain_pieces(p[v_off[:-1], 0], p[v_off[:-1], 1], phi[first_seg], k_flat[keep],
                          l_flat[keep], f_flat[keep], kept_off)
    return curves, vertex_s


# --- the road map ------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class RoadMap:
    """Geometry and signal timing of one segment's junction and its legs.

    Attributes:
        theta: (L,) outward heading of each leg at the junction.
        group: (L,) signal group of each leg (0 or 1).
        opposite: (L,) the leg across the junction (-1: none, the stem of a T).
        lanes: (L,) driving lanes per direction.
        lane_width_m: lane width.
        half_width_m: (L,) centre line to outer lane edge.
        curb_m: (L,) centre line to curb (outer edge of the parking lane).
        sidewalk_m: sidewalk width.
        edge_m: (L,) station (distance from the junction centre) where the leg's road begins.
        centre: outward centre line of every leg, from the junction centre (station 0).
        cycle_s: signal cycle length.
        green_s: (2,) green time per group; yellow and all-red follow each green.
        yellow_s: yellow time.
        all_red_s: all-red time.
        offset_s: time into the cycle at t = 0 of the simulation (start of burn-in).
    """

    theta: np.ndarray
    group: np.ndarray
    opposite: np.ndarray
    lanes: np.ndarray
    lane_width_m: float
    half_width_m: np.ndarray
    curb_m: np.ndarray
    sidewalk_m: float
    edge_m: np.ndarray
    centre: tuple[Curve, ...]
    cycle_s: float
    green_s: np.ndarray
    yellow_s: float
    all_red_s: float
    offset_s: float
    _cache: dict = dataclasses.field(default_factory=dict, compare=False, repr=False)

    @property
    def legs(self) -> int:
        """Number of legs."""
        return len(self.theta)

    def direction(self, leg: int, inbound: bool) -> Curve:
        """Centre line of one direction of a leg, from the junction edge outward or back to it."""
        key = ("dir", leg, inbound)
        if key not in self._cache:
            c = self.centre[leg]
            out = c.trim(float(self.edge_m[leg]), c.total)
            self._cache[key] = out.reversed() if inbound else out
        return self._cache[key]  # type: ignore[no-any-return]

    def lane(self, leg: int, inbound: bool, lateral_m: float) -> Curve:
        """A parallel of a direction's centre line (``lateral_m`` < 0: right of travel)."""
        key = ("lane", leg, inbound, round(lateral_m, 6))
        if key not in self._cache:
            self._cache[key] = self.direction(leg, inbound).offset(lateral_m)
        return self._cache[key]  # type: ignore[no-any-return]

    def lane_y(self, lane: int) -> float:
        """Lateral offset of lane ``lane`` (0 innermost) from its direction's centre line."""
        return -(lane + 0.5) * self.lane_width_m

    def signal_states(self, steps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Signal state and remaining green time per step and group.

        Returns:
            (steps, 2) int8 states (0 green, 1 yellow, 2 red) and (steps, 2) float remaining green
            seconds (0 when not green).
        """
        t = (np.arange(steps) * dt_s + self.offset_s) % self.cycle_s
        g0, g1 = self.green_s
        y, ar = self.yellow_s, self.all_red_s
        start = np.array([0.0, g0 + y + ar])  # phase start of each group's green
        tau = (t[:, None] - start[None, :]) % self.cycle_s
        green = tau < np.array([g0, g1])
        yellow = ~green & (tau < np.array([g0, g1]) + y)
        state = np.where(green, 0, np.where(yellow, 1, 2)).astype(np.int8)
        remaining = np.where(green, np.array([g0, g1]) - tau, 0.0)
        return state, remaining

    def left_phase(self, steps: int, dt_s: float) -> np.ndarray:
        """(steps, 2) bool: the first ``LEFT_PHASE_S`` of each green, when only left turns go.

        A leading protected left-turn phase: without it, left turners wait for a gap in dense
        oncoming traffic that a two-lane stream rarely leaves and block their lane for cycles.
        """
        t = (np.arange(steps) * dt_s + self.offset_s) % self.cycle_s
        g0, _ = self.green_s
        start = np.array([0.0, g0 + self.yellow_s + self.all_red_s])
        tau = (t[:, None] - start[None, :]) % self.cycle_s
        return tau < LEFT_PHASE_S


def _wrap(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _leg_centre(rng: np.random.Generator, config: SimConfig, theta: float, edge: float,
                max_dev: float) -> Curve:
    """Outward centre line of one leg: straight for 25 m past the junction edge, then bends."""
    lo_b, hi_b = np.deg2rad(config.road_bend_deg)
    for _ in range(20):
        straight0 = edge + 25.0 + rng.uniform(10.0, 40.0)
        pts = [np.zeros(2), straight0 * np.array([np.cos(theta), np.sin(theta)])]
        heading, dev, total = theta, 0.0, straight0
        while total < LEG_LENGTH_M + 60.0:
            length = rng.uniform(*config.road_bend_spacing_m)
            turn = 0.0
            if rng.uniform() < config.road_bend_prob:
                turn = rng.uniform(lo_b, hi_b) * rng.choice([-1.0, 1.0])
                if abs(dev + turn) > max_dev:
                    turn = -turn if abs(dev - turn) <= max_dev else 0.0
            dev += turn
            heading += turn
            pts.append(pts[-1] + length * np.array([np.cos(heading), np.sin(heading)]))
            total += length
        cap = np.full(len(pts), FAR)
        cap[1] = straight0 - edge - 25.0  # keep 25 m straight past the junction edge
        curve, _ = rounded_polyline(np.array(pts), frac=0.9, tangent_cap_m=cap)
        if curve.min_radius() >= ROAD_RADIUS_MIN_M:
            return curve
    # a straight leg always fits
    far = (LEG_LENGTH_M + 60.0) * np.array([np.cos(theta), np.sin(theta)])
    return rounded_polyline(np.array([np.zeros(2), far]))[0]


def build_road_map(rng: np.random.Generator, config: SimConfig, total_s: float) -> RoadMap:
    """Draws one segment's junction, legs and signal timing.

    Raises:
        InputError: when the settings admit no map with a drivable route (after retries).
    """
    w = config.lane_width_m
    jit = np.deg2rad(config.leg_angle_jitter_deg)
    for _ in range(30):
        base = rng.uniform(-np.pi, np.pi)
        if rng.uniform() < config.t_junction_prob:
            theta = base + np.array([0.0, np.pi + rng.uniform(-jit, jit),
                                     0.5 * np.pi + rng.uniform(-1.5 * jit, 1.5 * jit)])
            group = np.array([0, 0, 1])
            opposite = np.array([1, 0, -1])
        else:
            theta = base + np.arange(4) * 0.5 * np.pi + rng.uniform(-jit, jit, 4)
            group = np.array([0, 1, 0, 1])
            opposite = np.array([2, 3, 0, 1])
        theta = _wrap(theta)
        sep = np.abs(_wrap(theta[:, None] - theta[None, :]))
        np.fill_diagonal(sep, np.pi)
        if sep.min() < np.deg2rad(45.0):
            continue
        cross_lanes = int(rng.choice(np.array(config.lanes_cross_choices)))
        lanes = np.where(group == 0, config.lanes_main, cross_lanes).astype(np.int64)
        half = lanes * w
        curb = half + config.parking_width_m
        outer = curb + config.sidewalk_width_m
        edge = np.zeros(len(theta))
        for a in range(len(theta)):
            need = outer[a] + 2.0
            for b in range(len(theta)):
                phi = sep[a, b]
                if b == a or phi > np.deg2rad(170.0):
                    continue
                need = max(need, (outer[b] + outer[a] * np.cos(phi)) / np.sin(phi) + 2.0)
            edge[a] = need
        centres = tuple(_leg_centre(rng, config, float(theta[a]), float(edge[a]),
                                    max(0.0, 0.5 * float(np.min(sep[a])) - np.deg2rad(12.0)))
                        for a in range(len(theta)))
        green = rng.uniform(*config.green_s, size=2)
        cycle = float(green.sum() + 2 * (config.yellow_s + config.all_red_s))
        return RoadMap(theta=theta, group=group, opposite=opposite, lanes=lanes, lane_width_m=w,
                       half_width_m=half.astype(float), curb_m=curb.astype(float),
                       sidewalk_m=config.sidewalk_width_m, edge_m=edge, centre=centres,
                       cycle_s=cycle, green_s=green, yellow_s=config.yellow_s,
                       all_red_s=config.all_red_s, offset_s=float(rng.uniform(0.0, cycle)))
    raise InputError("no drivable junction: the legs never leave 45 degrees apart; "
                     "lower leg_angle_jitter_deg", column="leg_angle_jitter_deg")


# --- vehicle paths -----------------------------------------------------------------------------

@dataclasses.dataclass
class VehiclePaths:
    """Struct-of-arrays description of N vehicles (or cyclists) moving along curves.

    Attributes:
        curves: the distinct curves; vehicle ``i`` drives ``curves[curve[i]]``.
        curve: (N,) index into ``curves``.
        d0: (N,) lateral offset at the start (left positive).
        dd: (N,) total lateral offset change of the lane change / pull-out.
        s_c: (N,) arc length where the lateral change starts.
        len_c: (N,) length over which it happens.
        s_init: (N,) initial arc length.
        v_init: (N,) initial speed.
        v_des: (N,) desired speed.
        a_lat: (N,) lateral acceleration accepted in curves (speed limit ``sqrt(a_lat / |k|)``).
        a_max: (N,) maximum acceleration.
        b_comf: (N,) comfortable deceleration.
        headway_s: (N,) desired time headway.
        gap_min_m: (N,) minimum standstill gap.
        s_stop: (N,) arc length of the stop line (``-FAR``: none ahead).
        road: (N,) signal group whose signal applies.
        approach: (N,) leg the vehicle comes from (-1: none).
        oncoming: (N,) leg of the oncoming traffic a left turn yields to (-1: none).
        s_turn: (N,) arc length where a left turn starts (``-FAR``: not turning left).
        go_step: (N,) step before which the vehicle stays parked (pull-outs).
        length: (N,) box length. width: (N,) box width. height: (N,) box height.
        kind: (N,) ``KIND_CAR`` or ``KIND_CYCLIST``.
        lane_id: (N,) the lane the path starts on (``8 * leg + lane``, +100 for an exit lane;
            -1: an offset path); paths starting on one lane share its arc length.
        lc_curve: (N,) curve of the lane a lane change leads to (-1: none): once the change is
            complete the vehicle drives that curve (no lateral offset, so its speed stays smooth
            through the curvature steps of a bend).
        lc_first: (N,) index of the piece of ``curves[curve]`` where the exit lane begins (the
            pieces from there on are parallels of ``curves[lc_curve]``'s).
    """

    curves: list[Curve]
    curve: np.ndarray
    d0: np.ndarray
    dd: np.ndarray
    s_c: np.ndarray
    len_c: np.ndarray
    s_init: np.ndarray
    v_init: np.ndarray
    v_des: np.ndarray
    a_lat: np.ndarray
    a_max: np.ndarray
    b_comf: np.ndarray
    headway_s: np.ndarray
    gap_min_m: np.ndarray
    s_stop: np.ndarray
    road: np.ndarray
    approach: np.ndarray
    oncoming: np.ndarray
    s_turn: np.ndarray
    go_step: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    kind: np.ndarray
    lane_id: np.ndarray
    lc_curve: np.ndarray
    lc_first: np.ndarray

    def __len__(self) -> int:
        return len(self.curve)

    def _arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name != "curves"}

    def select(self, keep: np.ndarray) -> VehiclePaths:
        """The vehicles where ``keep`` (bool or indices)."""
        return VehiclePaths(curves=self.curves, **{k: v[keep] for k, v in self._arrays().items()})

    @staticmethod
    def concat(parts: list[VehiclePaths]) -> VehiclePaths:
        """Concatenates path sets."""
        curves: list[Curve] = []
        arrays: dict[str, list[np.ndarray]] = {}
        for p in parts:
            for k, v in p._arrays().items():
                if k == "curve":
                    v = v + len(curves)
                elif k == "lc_curve":
                    v = np.where(v >= 0, v + len(curves), -1)
                arrays.setdefault(k, []).append(v)
            curves.extend(p.curves)
        return VehiclePaths(curves=curves, **{k: np.concatenate(v) for k, v in arrays.items()})


@dataclasses.dataclass
class StaticObjects:
    """Objects that never move (parked vehicles).

    Attributes:
        xy: (N, 2) map positions. heading: (N,). length, width, height: (N,).
    """

    xy: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray

    def __len__(self) -> int:
        return len(self.heading)

    def select(self, keep: np.ndarray) -> StaticObjects:
        """The objects where ``keep``."""
        return StaticObjects(**{k: v[keep] for k, v in vars(self).items()})


def vehicle_sizes(rng: np.random.Generator, n: int, long_prob: float) -> tuple[np.ndarray, ...]:
    """Draws (length, width, height) of n vehicles: cars, SUVs/vans and a few trucks/buses."""
    u = rng.uniform(size=n)
    long_ = u < long_prob
    suv = ~long_ & (u < long_prob + 0.3)
    length = np.where(long_, rng.uniform(7.5, 12.5, n),
                      np.where(suv, rng.uniform(4.7, 5.6, n), rng.uniform(4.1, 4.9, n)))
    width = np.where(long_, rng.uniform(2.4, 2.6, n),
                     np.where(suv, rng.uniform(1.9, 2.1, n), rng.uniform(1.75, 1.95, n)))
    height = np.where(long_, rng.uniform(2.9, 3.6, n),
                      np.where(suv, rng.uniform(1.7, 2.1, n), rng.uniform(1.4, 1.65, n)))
    return length, width, height


def _connector(e: tuple[float, float, float], s: tuple[float, float, float],
               radius_m: tuple[float, float]) -> Curve | None:
    """A transition path from pose ``e`` (end of an inbound lane) to pose ``s`` (an exit lane)."""
    d1 = np.array([np.cos(e[2]), np.sin(e[2])])
    d2 = np.array([np.cos(s[2]), np.sin(s[2])])
    gap = np.array([s[0] - e[0], s[1] - e[1]])
    cross = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(cross) < np.sin(np.deg2rad(4.0)):
        along = float(gap @ d1)
        lateral = float(-d1[1] * gap[0] + d1[0] * gap[1])
        if along < 2.0 or float(d1 @ d2) < 0:
            return None
        if abs(lateral) < 0.05:
            return Curve.from_pieces(e[0], e[1], e[2], np.zeros(1), np.array([along]))
        pts = np.array([[e[0], e[1]], [e[0], e[1]] + along / 3 * d1, [s[0], s[1]] - along / 3 * d2,
                        [s[0], s[1]]])
        curve, _ = rounded_polyline(pts, frac=1.0)
    else:
        t1 = (gap[0] * d2[1] - gap[1] * d2[0]) / cross
        t2 = (d1[0] * gap[1] - d1[1] * gap[0]) / cross
        if t1 < 0.5 or t2 < 0.5:
            return None
        x = np.array([e[0], e[1]]) + t1 * d1
        curve, _ = rounded_polyline(np.array([[e[0], e[1]], x, [s[0], s[1]]]), frac=0.98,
                                    radius_max_m=radius_m[1])
    if curve.min_radius() < radius_m[0]:
        return None
    return curve


@dataclasses.dataclass(frozen=True)
class Route:
    """A path through the junction and where its parts begin."""

    curve: Curve
    s_stop: float
    s_turn: float
    s_exit: float
    left: bool
    exit_leg: int
    exit_lane: int
    lane_id: int
    first_exit_piece: int


class Router:
    """Builds (and caches) lanes, connectors and routes of one road map."""

    def __init__(self, roads: RoadMap, config: SimConfig) -> None:
        self.roads = roads
        self.config = config
        self._conn: dict[tuple[int, int, int, int, float], Curve | None] = {}
        self._route: dict[tuple[int, int, int, int, float], Route | None] = {}
        self._kinds: dict[tuple[int, int], np.ndarray] = {}

    def turn_delta(self, a: int, b: int) -> float:
        """Heading change of going from leg ``a`` into leg ``b`` at the junction."""
        r = self.roads
        return float(_wrap(r.theta[b] - r.theta[a] - np.pi))

    def connector(self, a: int, i: int, b: int, j: int, extra: float) -> Curve | None:
        """The junction path from lane ``i`` of leg ``a`` to lane ``j`` of leg ``b``."""
        key = (a, i, b, j, extra)
        if key not in self._conn:
            r = self.roads
            inb = r.lane(a, True, r.lane_y(i) + extra)
            out = r.lane(b, False, r.lane_y(j) + extra)
            rad = self.config.turn_radius_m
            self._conn[key] = _connector(inb.end_pose(), (float(out.x[0]), float(out.y[0]),
                                                          float(out.h[0])), rad)
        return self._conn[key]

    def route(self, a: int, i: int, b: int, j: int, extra: float = 0.0) -> Route | None:
        """The full path from the far end of lane ``i`` of leg ``a`` into lane ``j`` of leg ``b``."""
        key = (a, i, b, j, extra)
        if key not in self._route:
            r = self.roads
            conn = self.connector(a, i, b, j, extra)
            if conn is None:
                self._route[key] = None
            else:
                inb = r.lane(a, True, r.lane_y(i) + extra)
                out = r.lane(b, False, r.lane_y(j) + extra)
                curve = Curve.concat([inb, conn, out]).extended()
                s_turn = inb.total
                self._route[key] = Route(curve, s_turn - STOP_BACK_M, s_turn,
                                         s_turn + conn.total, self.turn_delta(a, b) > np.deg2rad(40),
                                         b, j, 8 * a + i if extra == 0.0 else -1,
                                         len(inb.k) + len(conn.k))
        return self._route[key]

    def choose(self, rng: np.random.Generator, a: int, lane: int, want: int, extra: float = 0.0
               ) -> Route | None:
        """A route from lane ``lane`` of leg ``a``: ``want`` 0 straight, 1 right, 2 left.

        Right turns leave from the rightmost lane into the rightmost exit lane, left turns from the
        innermost into the innermost; a wish that the lane or the junction cannot serve falls
        back to another exit.
        """
        r = self.roads
        # the turn kind of every exit depends only on the legs' angles: computed once per leg
        key = (a, id(r.theta))
        kinds = self._kinds.get(key)
        if kinds is None:
            deltas = np.array([self.turn_delta(a, b) if b != a else np.nan
                               for b in range(r.legs)])
            kinds = np.where(np.isnan(deltas), -1,
                             np.where(deltas < -np.deg2rad(40), 1,
                                      np.where(deltas > np.deg2rad(40), 2, 0)))
            self._kinds[key] = kinds
        nl = int(r.lanes[a])
        order = [want] + [k for k in (0, 1, 2) if k != want]
        for kind in order:
            if kind == 1 and lane != nl - 1 and kind != order[-1]:
                continue
            if kind == 2 and lane != 0 and kind != order[-1]:
                continue
            cands = np.flatnonzero(kinds == kind)
            rng.shuffle(cands)
            for b in cands:
                nb = int(r.lanes[b])
                j = nb - 1 if kind == 1 else (0 if kind == 2 else min(lane, nb - 1))
                route = self.route(a, lane, int(b), j, extra)
                if route is not None:
                    return route
        return None


def _draw_maneuver(rng: np.random.Generator, probs: tuple[float, float], n: int) -> np.ndarray:
    r = rng.uniform(size=n)
    return np.where(r < probs[0], 1, np.where(r < probs[0] + probs[1], 2, 0))


def _spacing_positions(rng: np.random.Generator, lo: float, hi: float, spacing: float) -> np.ndarray:
    """Arc lengths of vehicles in one lane between lo and hi (gamma gaps, >= 6 m)."""
    if hi <= lo:
        return np.zeros(0)
    n_max = int((hi - lo) / 6.0) + 2
    gaps = 6.0 + rng.gamma(2.0, max(spacing - 6.0, 1.0) / 2.0, size=n_max)
    u = lo + rng.uniform(0, spacing) + np.cumsum(gaps) - gaps[0]
    return u[u < hi]


def _new_paths(rng: np.random.Generator, config: SimConfig, curves: list[Curve],
               curve: np.ndarray, s_init: np.ndarray, kind: int) -> VehiclePaths:
    """Vehicles with default dynamics on ``curves[curve]`` at ``s_init``."""
    n = len(curve)
    length, width, height = vehicle_sizes(rng, n, config.long_vehicle_prob)
    if kind == KIND_CYCLIST:
        length = rng.uniform(1.6, 1.9, n)
        width = rng.uniform(0.55, 0.8, n)
        height = rng.uniform(1.6, 1.85, n)
        v_des = rng.uniform(*config.cyclist_speed_mps, size=n)
        a_max = rng.uniform(0.6, 1.0, n)
        a_lat = rng.uniform(1.2, 2.0, n)
    else:
        v_des = rng.uniform(*config.vehicle_speed_mps, size=n) * np.where(length > 7, 0.85, 1.0)
        a_max = rng.uniform(1.2, 2.0, n) * np.where(length > 7, 0.6, 1.0)
        a_lat = rng.uniform(*config.turn_lateral_accel_mps2, size=n) * np.where(length > 7, 0.7, 1.0)
    z = np.zeros(n)
    return VehiclePaths(
        curves=curves, curve=np.asarray(curve, np.int64), d0=z.copy(), dd=z.copy(), s_c=z.copy(),
        len_c=np.ones(n), s_init=np.asarray(s_init, float), v_init=v_des * rng.uniform(0.5, 1.0, n),
        v_des=v_des, a_lat=a_lat, a_max=a_max, b_comf=rng.uniform(1.5, 2.5, n),
        headway_s=rng.uniform(1.0, 1.8, n), gap_min_m=rng.uniform(1.5, 3.0, n),
        s_stop=np.full(n, -FAR), road=np.zeros(n, np.int64), approach=np.full(n, -1, np.int64),
        oncoming=np.full(n, -1, np.int64), s_turn=np.full(n, -FAR),
        go_step=np.zeros(n, np.int64), length=length, width=width, height=height,
        kind=np.full(n, kind, np.int64), lane_id=np.full(n, -1, np.int64),
        lc_curve=np.full(n, -1, np.int64), lc_first=np.zeros(n, np.int64))


class _Builder:
    """Collects vehicles on routes (curves are shared between vehicles of one route)."""

    def __init__(self, router: Router) -> None:
        self.router = router
        self.curves: list[Curve] = []
        self._ids: dict[int, int] = {}
        self.rows: list[dict[str, float]] = []

    def curve_id(self, curve: Curve) -> int:
        key = id(curve)
        if key not in self._ids:
            self._ids[key] = len(self.curves)
            self.curves.append(curve)
        return self._ids[key]

    def add_route(self, route: Route, a: int, s_init: float, **extra: float) -> None:
        roads = self.router.roads
        lane = int(route.lane_id)
        self.rows.append(dict(curve=self.curve_id(route.curve), s_init=s_init, lane_id=lane,
                              lc_first=route.first_exit_piece,
                              s_stop=route.s_stop if s_init < route.s_stop - 0.5 else -FAR,
                              road=roads.group[a], approach=a,
                              oncoming=roads.opposite[a] if route.left else -1,
                              s_turn=route.s_turn if route.left else -FAR,
                              s_exit=route.s_exit, exit_leg=route.exit_leg,
                              exit_lane=route.exit_lane, **extra))

    def add_outbound(self, b: int, j: int, s_init: float, extra_y: float = 0.0,
                     **extra: float) -> None:
        roads = self.router.roads
        key = ("outext", b, j, extra_y)
        if key not in roads._cache:
            roads._cache[key] = roads.lane(b, False, roads.lane_y(j) + extra_y).extended()
        lane = 100 + 8 * b + j if extra_y == 0.0 else -1
        self.rows.append(dict(curve=self.curve_id(roads._cache[key]), s_init=s_init, lane_id=lane,
                              lc_first=0, s_stop=-FAR,
                              road=0, approach=-1, oncoming=-1, s_turn=-FAR, s_exit=0.0,
                              exit_leg=b, exit_lane=j, **extra))

    def table(self) -> dict[str, np.ndarray]:
        keys = ("curve", "s_init", "s_stop", "road", "approach", "oncoming", "s_turn", "s_exit",
                "exit_leg", "exit_lane", "lane_id", "lc_first")
        return {k: np.array([r[k] for r in self.rows], float) for k in keys}


def _finish(rng: np.random.Generator, config: SimConfig, b: _Builder, kind: int,
            lane_change: bool) -> tuple[VehiclePaths, dict[str, np.ndarray]]:
    t = b.table()
    paths = _new_paths(rng, config, b.curves, t["curve"].astype(np.int64), t["s_init"], kind)
    paths.s_stop = t["s_stop"]
    paths.road = t["road"].astype(np.int64)
    paths.approach = t["approach"].astype(np.int64)
    paths.oncoming = t["oncoming"].astype(np.int64)
    paths.s_turn = t["s_turn"]
    paths.lane_id = t["lane_id"].astype(np.int64)
    paths.lc_first = t["lc_first"].astype(np.int64)
    if lane_change:
        _lane_changes(rng, config, b.router.roads, paths, t)
    return paths, t


def _lane_changes(rng: np.random.Generator, config: SimConfig, roads: RoadMap,
                  paths: VehiclePaths, t: dict[str, np.ndarray],
                  prob: float | None = None) -> None:
    """Lane changes on the exit road (after the junction), to an adjacent lane."""
    n = len(paths)
    exit_lanes = roads.lanes[t["exit_leg"].astype(np.int64)]
    lane = t["exit_lane"].astype(np.int64)
    p = config.lane_change_prob if prob is None else prob
    lc = (rng.uniform(size=n) < p) & (exit_lanes > 1)
    target = np.where(lane == 0, 1, np.where(lane == exit_lanes - 1, lane - 1,
                                             lane + rng.choice([-1, 1], size=n)))
    start = np.maximum(t["s_exit"], paths.s_init) + rng.uniform(5.0, 120.0, n)
    paths.dd = np.where(lc, (lane - target) * roads.lane_width_m, 0.0)
    paths.s_c = start
    paths.len_c = rng.uniform(35.0, 60.0, n)
    ids: dict[tuple[int, int], int] = {}
    for i in np.flatnonzero(lc):
        key = (int(t["exit_leg"][i]), int(target[i]))
        if key not in ids:
            ids[key] = len(paths.curves)
            paths.curves.append(roads.lane(key[0], False, roads.lane_y(key[1])).extended())
        paths.lc_curve[i] = ids[key]


def moving_vehicles(rng: np.random.Generator, config: SimConfig, router: Router) -> VehiclePaths:
    """Lane-following vehicles on every lane of every leg, turning at the junction, changing lanes."""
    roads = router.roads
    spacing = rng.uniform(*config.moving_spacing_m)
    b = _Builder(router)
    for a in range(roads.legs):
        for i in range(int(roads.lanes[a])):
            inb = roads.lane(a, True, roads.lane_y(i))
            # platoons and queues near the junction; upstream the arrival flow stays below the
            # junction's capacity (denser filling jams every approach within a cycle)
            near_lo = inb.total - STOP_BACK_M - NEAR_FILL_M
            s0 = np.concatenate([
                _spacing_positions(rng, 0.0, near_lo, UPSTREAM_SPACING_FACTOR * spacing),
                _spacing_positions(rng, near_lo, inb.total - STOP_BACK_M - 3.0, spacing)])
            want = _draw_maneuver(rng, config.turn_probs, len(s0))
            for s, w in zip(s0, want, strict=True):
                route = router.choose(rng, a, i, int(w))
                if route is not None:
                    b.add_route(route, a, float(s))
        for j in range(int(roads.lanes[a])):
            out = roads.lane(a, False, roads.lane_y(j))
            for s in _spacing_positions(rng, 4.0, min(out.total, PED_REACH_M + 40.0), spacing):
                b.add_outbound(a, j, float(s))
    paths, _ = _finish(rng, config, b, KIND_CAR, lane_change=True)
    return _drop_overlaps(paths)


def _drop_overlaps(paths: VehiclePaths) -> VehiclePaths:
    """Drops vehicles that start overlapping their predecessor on the same curve."""
    order = np.lexsort((paths.s_init, paths.curve))
    keep = np.ones(len(paths), bool)
    prev = -1
    for k in order:
        if prev >= 0 and paths.curve[prev] == paths.curve[k] and (
                paths.s_init[k] - paths.s_init[prev]
                < 0.5 * (paths.length[k] + paths.length[prev]) + 2.0):
            keep[k] = False
            continue
        prev = k
    return paths.select(keep)


def ego_path(rng: np.random.Generator, config: SimConfig, router: Router, before_m: float,
             ego_v: float) -> tuple[VehiclePaths, int]:
    """The ego: on a random leg toward the junction, turning at it with ``ego_turn_prob``.

    Args:
        rng: random stream.
        config: world configuration.
        router: routes of the map.
        before_m: distance of the ego's front before the stop line at the start of the burn-in
            (negative: past it).
        ego_v: desired speed.

    Returns:
        The ego's path and the leg it comes from.

    Raises:
        InputError: when no leg offers a drivable route.
    """
    roads = router.roads
    legs = rng.permutation(roads.legs)
    want = 0
    if rng.uniform() < config.ego_turn_prob:
        want = 1 if rng.uniform() < 0.5 else 2
    for a in legs:
        nl = int(roads.lanes[a])
        lane = nl - 1 if want == 1 else (0 if want == 2 else int(rng.integers(nl)))
        route = router.choose(rng, int(a), lane, want)
        if route is None:
            continue
        b = _Builder(router)
        s_init = float(np.clip(route.s_stop - before_m - 2.5, 5.0, route.curve.total - 10.0))
        b.add_route(route, int(a), s_init)
        paths, t = _finish(rng, config, b, KIND_CAR, lane_change=False)
        _lane_changes(rng, config, roads, paths, t, prob=config.ego_lane_change_prob)
        paths.v_des[:] = ego_v
        paths.v_init[:] = 0.8 * ego_v
        paths.length[:], paths.width[:], paths.height[:] = 4.9, 1.95, 1.75
        paths.a_lat[:] = rng.uniform(*config.turn_lateral_accel_mps2)
        return paths, int(a)
    raise InputError("no drivable route through the junction for the ego; check turn_radius_m "
                     "and leg_angle_jitter_deg", column="turn_radius_m")


def cyclists(rng: np.random.Generator, config: SimConfig, router: Router) -> VehiclePaths:
    """Cyclists near the right edge of the rightmost lane, turning at the junction like traffic."""
    roads = router.roads
    n = int(rng.integers(config.cyclists[0], config.cyclists[1] + 1))
    lateral = -(0.5 * roads.lane_width_m - 0.3)  # the right edge of the lane
    b = _Builder(router)
    for _ in range(n):
        a = int(rng.integers(roads.legs))
        nl = int(roads.lanes[a])
        if rng.uniform() < 0.6:
            route = router.choose(rng, a, nl - 1, int(_draw_maneuver(rng, config.turn_probs, 1)[0]),
                                  extra=lateral)
            if route is None:
                continue
            s0 = route.s_turn - rng.uniform(25.0, 160.0)
            b.add_route(route, a, float(max(s0, 0.0)))
        else:
            b.add_outbound(a, nl - 1, float(rng.uniform(5.0, 200.0)), extra_y=lateral)
    paths, _ = _finish(rng, config, b, KIND_CYCLIST, lane_change=False)
    return _drop_overlaps(paths)


# --- parked vehicles -----------------------------------------------------------------------------

@dataclasses.dataclass
class _Curbside:
    """Parked vehicles along the parking lanes, with where they stand on their direction."""

    leg: np.ndarray
    inbound: np.ndarray
    s_park: np.ndarray  # arc length along the parking-lane curve
    forward: np.ndarray


def parked_vehicles(rng: np.random.Generator, config: SimConfig, roads: RoadMap
                    ) -> tuple[StaticObjects, _Curbside]:
    """Vehicles parked along every curb (driveway gaps, 5 % against the traffic) and in lots."""
    occupancy = rng.uniform(*config.parking_occupancy)
    xs, hs, ls, ws, hts = [], [], [], [], []
    legs, inb, s_p, fwd = [], [], [], []
    for a in range(roads.legs):
        y_park = -(roads.half_width_m[a] + 0.5 * config.parking_width_m)
        for inbound in (True, False):
            curve = roads.lane(a, inbound, y_park)
            hi = min(curve.total, LEG_LENGTH_M)
            n_max = int(hi / 4.0) + 2
            length, width, height = vehicle_sizes(rng, n_max, config.long_vehicle_prob * 0.5)
            spot = length + rng.uniform(0.8, 2.8, n_max)
            along = np.cumsum(spot) - spot / 2
            clear_lo, clear_hi = (0.0, curve.total - STOP_BACK_M - 8.0) if inbound else (8.0, FAR)
            keep = ((along < hi) & (along > clear_lo) & (along < clear_hi)
                    & (rng.uniform(size=n_max) < occupancy))
            keep &= np.sin(along / rng.uniform(25, 60) + rng.uniform(0, 6.3)) < 0.85  # driveways
            k = int(keep.sum())
            along = along[keep]
            x, y, h = curve.pose_at(along)
            lat = rng.normal(0, 0.15, k)
            forward = rng.uniform(size=k) < 0.95
            xs.append(np.stack([x - lat * np.sin(h), y + lat * np.cos(h)], 1))
            hs.append(h + np.where(forward, 0.0, np.pi) + rng.normal(0, 0.03, k))
            ls.append(length[keep])
            ws.append(width[keep])
            hts.append(height[keep])
            legs.append(np.full(k, a))
            inb.append(np.full(k, inbound))
            s_p.append(along)
            fwd.append(forward)
    curbside = _Curbside(np.concatenate(legs), np.concatenate(inb), np.concatenate(s_p),
                         np.concatenate(fwd))
    n_curb = len(curbside.leg)
    for a in range(roads.legs):
        for side in (-1.0, 1.0):
            if rng.uniform() < config.parking_lot_prob:
                lot = _parking_lot(rng, roads, a, side)
                if lot is not None:
                    xs.append(lot[0])
                    hs.append(lot[1])
                    m = len(lot[1])
                    length, width, height = vehicle_sizes(rng, m, 0.0)
                    ls.append(length)
                    ws.append(width)
                    hts.append(height)
    objs = StaticObjects(xy=np.concatenate(xs).reshape(-1, 2), heading=np.concatenate(hs),
                         length=np.concatenate(ls), width=np.concatenate(ws),
                         height=np.concatenate(hts))
    assert n_curb <= len(objs)
    return objs, curbside


def _parking_lot(rng: np.random.Generator, roads: RoadMap, a: int, side: float
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """Vehicles in a lot behind a sidewalk: rows of perpendicular or angled bays."""
    curve = roads.direction(a, False)
    station = rng.uniform(20.0, 220.0)
    x, y, h = (float(v[0]) for v in curve.pose_at(np.array([station])))
    u = np.array([np.cos(h), np.sin(h)])
    n_out = side * np.array([-np.sin(h), np.cos(h)])
    origin = np.array([x, y]) + n_out * (roads.curb_m[a] + roads.sidewalk_m + rng.uniform(2.0, 6.0))
    angle = float(rng.choice(np.array([90.0, 90.0, 60.0, 45.0])))
    alpha = np.deg2rad(angle)
    pitch = 2.7 / np.sin(alpha)
    depth = 4.8 * np.sin(alpha) + 1.0 * np.cos(alpha)
    lot_len = rng.uniform(30.0, 80.0)
    rows = int(rng.integers(1, 4))
    occ = rng.uniform(0.3, 0.8)
    lean = rng.choice(np.array([-1.0, 1.0]))
    n_st = int(lot_len / pitch)
    along = pitch * (np.arange(n_st) + 0.5)
    pts, heads = [], []
    h_out = np.arctan2(n_out[1], n_out[0])
    for row in range(rows):
        for half in (0, 1):
            depth_c = row * (2 * depth + 6.5) + half * (depth + 6.5) + 0.5 * depth
            keep = rng.uniform(size=n_st) < occ
            k = int(keep.sum())
            p = (origin[None] + along[keep, None] * u[None] + depth_c * n_out[None]
                 + rng.normal(0, 0.1, (k, 2)))
            if angle == 90.0:
                head = h_out + np.where(rng.uniform(size=k) < 0.5, 0.0, np.pi)
            else:
                head = np.full(k, h_out + lean * (0.5 * np.pi - alpha) + (np.pi if half else 0.0))
            pts.append(p)
            heads.append(head + rng.normal(0, 0.04, k))
    xy = np.concatenate(pts).reshape(-1, 2)
    if len(xy) == 0:
        return None
    # a bend may bring a road close to the lot: keep the lot off every road
    for b in range(roads.legs):
        c = roads.centre[b]
        sx, sy, _ = c.pose_at(np.arange(0.0, c.total, 4.0))
        dist = np.hypot(xy[:, None, 0] - sx[None], xy[:, None, 1] - sy[None]).min(axis=1)
        if np.any(dist < roads.curb_m[b] + roads.sidewalk_m + 2.0):
            return None
    return xy, wrap_heading(np.concatenate(heads))


def wrap_heading(h: np.ndarray) -> np.ndarray:
    """Wraps angles to [-pi, pi)."""
    return _wrap(h)


def pullouts(rng: np.random.Generator, config: SimConfig, router: Router, parked: StaticObjects,
             curbside: _Curbside, window: list[tuple[int, bool, float, float]], burn_steps: int,
             steps: int, count: int | None = None, go_late: bool = False
             ) -> tuple[VehiclePaths, np.ndarray]:
    """Turns a few parked cars into vehicles that pull out into the adjacent lane.

    Args:
        rng: random stream.
        config: world configuration.
        router: routes of the map.
        parked: the parked vehicles (curb parking first).
        curbside: where the curb-parked ones stand.
        burn_steps: steps of the burn-in.
        steps: recorded steps.
        window: (leg, inbound, lo, hi) arc-length windows of parking-lane curves to draw from.
        count: number to draw (default: ``config.pullouts``).
        go_late: start moving anywhere up to 1.2 x the segment (a parked ego may never leave).

    Returns:
        The pull-out vehicles and the indices of the parked vehicles they replace.
    """
    roads = router.roads
    n_curb = len(curbside.leg)
    ok = np.zeros(n_curb, bool)
    for leg, inbound, lo, hi in window:
        ok |= ((curbside.leg == leg) & (curbside.inbound == inbound) & (curbside.s_park > lo)
               & (curbside.s_park < hi))
    ok &= curbside.forward & (parked.length[:n_curb] < 7)
    # room to steer out: nothing parked within 7 m ahead on the same parking lane
    same = ((curbside.leg[:, None] == curbside.leg[None]) & (curbside.inbound[:, None]
                                                            == curbside.inbound[None]))
    ahead = curbside.s_park[None, :] - curbside.s_park[:, None]
    bumper = ahead - 0.5 * (parked.length[:n_curb, None] + parked.length[None, :n_curb])
    blocked = (same & (ahead > 0) & (bumper < 7.0)).any(axis=1)
    cand = np.flatnonzero(ok & ~blocked)
    want = int(rng.integers(config.pullouts[0], config.pullouts[1] + 1)) if count is None else count
    k = min(len(cand), want)
    if k == 0:
        return _empty_paths(), np.zeros(0, np.int64)
    idx = np.sort(rng.choice(cand, size=k, replace=False))
    b = _Builder(router)
    y_park = -(roads.half_width_m + 0.5 * config.parking_width_m)
    d0, used = [], []
    for p in idx:
        a = int(curbside.leg[p])
        nl = int(roads.lanes[a])
        y_lane = roads.lane_y(nl - 1)
        park = roads.lane(a, bool(curbside.inbound[p]), float(y_park[a]))
        s_lane = _map_offset_s(park, float(y_park[a]), y_lane, float(curbside.s_park[p]))
        if curbside.inbound[p]:
            route = router.choose(rng, a, nl - 1, int(_draw_maneuver(rng, config.turn_probs, 1)[0]))
            if route is None:
                continue
            b.add_route(route, a, s_lane)
        else:
            b.add_outbound(a, nl - 1, s_lane)
        d0.append(float(y_park[a]) - y_lane)
        used.append(p)
    if not b.rows:
        return _empty_paths(), np.zeros(0, np.int64)
    paths, _ = _finish(rng, config, b, KIND_CAR, lane_change=False)
    m = len(paths)
    idx = np.array(used, np.int64)
    paths.d0 = np.array(d0)
    paths.dd = -paths.d0
    paths.s_c = paths.s_init + 0.5
    paths.len_c = rng.uniform(12.0, 16.0, m)
    paths.v_init[:] = 0.0
    paths.length[:], paths.width[:], paths.height[:] = (parked.length[idx], parked.width[idx],
                                                        parked.height[idx])
    span = 1.2 if go_late else 0.7
    paths.go_step[:] = burn_steps + rng.integers(0, max(1, int(span * steps)), m)
    return paths, idx


def _map_offset_s(curve_from: Curve, y_from: float, y_to: float, s: float) -> float:
    """Arc length on the parallel at ``y_to`` of the point at ``s`` on the parallel at ``y_from``."""
    st = curve_from.starts
    j = int(np.clip(np.searchsorted(st, s, side="right") - 1, 0, len(st) - 1))
    # both are parallels of one centre line with curvature k0: k = k0 / (1 - k0 y)
    k = curve_from.k
    k0 = k / (1.0 + k * y_from)
    ratio = (1.0 - k0 * y_to) / (1.0 - k0 * y_from)
    lengths_to = curve_from.length * ratio
    return float(lengths_to[:j].sum() + (s - st[j]) * ratio[j])


def _empty_paths() -> VehiclePaths:
    z = np.zeros(0)
    zi = np.zeros(0, np.int64)
    return VehiclePaths(curves=[], curve=zi, d0=z, dd=z, s_c=z, len_c=z, s_init=z, v_init=z,
                        v_des=z, a_lat=z, a_max=z, b_comf=z, headway_s=z, gap_min_m=z, s_stop=z,
                        road=zi, approach=zi, oncoming=zi, s_turn=z, go_step=zi, length=z, width=z,
                        height=z, kind=zi, lane_id=zi, lc_curve=zi, lc_first=zi)


# --- pedestrians ---------------------------------------------------------------------------------

@dataclasses.dataclass
class Walkers:
    """P pedestrians walking curves with stops (see ``agents.simulate_walkers``).

    Attributes:
        curves: distinct walk curves; pedestrian ``p`` walks ``curves[curve[p]]``.
        curve: (P,) index into ``curves``.
        d0: (P,) constant lateral offset from the curve (group members walk side by side).
        stop_s: (P, K) arc lengths where the pedestrian stops (the last used one is the end).
        dwell_s: (P, K) wait at each stop before leaving it (``FAR``: stays).
        wait_group: (P, K) signal group whose red the pedestrian waits for before leaving a stop
            (the crossed leg's group; -1: none).
        cross_m: (P, K) length of the crossing after a stop (it needs that walk time of green
            left, plus 2 s).
        v_des: (P,) preferred speed. speed_factor: (S, P) slowly varying share of it per step.
        a_up: (P,) acceleration. b_down: (P,) comfortable deceleration.
        length, width, height: (P,) box sizes.
    """

    curves: list[Curve]
    curve: np.ndarray
    d0: np.ndarray
    stop_s: np.ndarray
    dwell_s: np.ndarray
    wait_group: np.ndarray
    cross_m: np.ndarray
    v_des: np.ndarray
    speed_factor: np.ndarray
    a_up: np.ndarray
    b_down: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray

    def __len__(self) -> int:
        return len(self.v_des)


_K_STOPS = 4
_WalkerRow = tuple[int, list[float], list[float], list[int], list[float], float]


def walkers(rng: np.random.Generator, config: SimConfig, roads: RoadMap, steps: int,
            near_xy: np.ndarray | None = None, near_m: float = FAR) -> Walkers:
    """Pedestrians on the sidewalks.

    Standing, walking (changing speed, stopping), crossing at the crosswalks (waiting for the walk
    signal), jaywalking; some in groups. ``steps`` is the number of simulated steps (the speed
    schedule). Pedestrians whose start lies farther than ``near_m`` from every point of
    ``near_xy`` (M, 2) are drawn but not built (they can never come into view).

    Each pedestrian draws from its own stream, and none of its draws depends on its geometry, so
    the draws come first (per pedestrian) and the geometry of all of them after, in a few array
    operations (the same arithmetic, element for element, as building them one by one).
    """
    density = rng.uniform(*config.pedestrians_per_100m) / 100.0
    walk_len_s = config.frames * config.dt_s + 20.0
    subs: list[np.random.Generator] = []
    leg_side: list[tuple[int, float]] = []
    for a in range(roads.legs):
        hi = min(roads.direction(a, False).total, PED_REACH_M)
        for side in (-1.0, 1.0):
            n = int(rng.poisson(density * hi))
            for _ in range(n):
                # each pedestrian from its own stream: skipping one far away changes no other
                subs.append(np.random.default_rng(int(rng.integers(2**62))))
                leg_side.append((a, side))
    totals = [roads.direction(a, False).total for a in range(roads.legs)]
    starts = [_walk_start(sub, config, totals[a]) for sub, (a, _) in zip(subs, leg_side, strict=True)]
    near = np.ones(len(subs), bool)
    if near_xy is not None and subs:
        legs = np.array([a for a, _ in leg_side])
        sides = np.array([side for _, side in leg_side])
        sta = np.array([st[-1] for st in starts])
        for a in range(roads.legs):
            rows = np.flatnonzero(legs == a)
            x, y, h = roads.direction(a, False).pose_at(sta[rows])
            curb = float(roads.curb_m[a])
            px, py = x - sides[rows] * curb * np.sin(h), y + sides[rows] * curb * np.cos(h)
            d2 = ((near_xy[None, :, 0] - px[:, None]) ** 2
                  + (near_xy[None, :, 1] - py[:, None]) ** 2).min(axis=1)
            near[rows] = ~(d2 > near_m ** 2)
    plans = [_walk_plan(subs[q], config, roads, *leg_side[q], walk_len_s, starts[q],
                        totals[leg_side[q][0]])
             for q in np.flatnonzero(near)]
    curves, rows_ = _build_walks(roads, [pl for pl in plans if pl is not None])
    return _finish_walkers(rng, config, curves, rows_, steps)


def _walk_start(rng: np.random.Generator, config: SimConfig, total: float
                ) -> tuple[float, bool, bool, bool, bool, float]:
    """A pedestrian's first draws: speed, what it does, its direction and start station.

    ``total`` is the length of the leg's centre line.
    """
    hi = min(total, PED_REACH_M)
    v = _uniform(rng, 0.9, 1.7)
    r = rng.random()
    toward = rng.random() < 0.5
    standing = r < config.standing_frac
    r -= config.standing_frac
    rest = 1.0 - config.standing_frac
    crossing = not standing and r < config.crossing_frac * rest
    jaywalk = not standing and not crossing and r < (config.crossing_frac
                                                      + config.jaywalk_frac) * rest
    sta = _uniform(rng, CROSSWALK_M + 6.0, 60.0) if crossing else _uniform(
        rng, 20.0 if jaywalk else 0.0, hi)
    return v, toward, standing, crossing, jaywalk, sta


@dataclasses.dataclass
class _WalkPlan:
    """The draws of one pedestrian's walk, before its geometry.

    Attributes:
        kind: 0 standing, 1 along the sidewalk, 2 crossing (at the crosswalk or jaywalking).
        a, side, v: leg, sidewalk side, preferred speed.
        stations: station arrays along the leg's centre line whose poses the walk needs.
        lateral: per station array, the signed lateral offsets of its points (None: none).
        off, head: standing: lateral offset and heading.
        mid: sidewalk: the vertex of the intermediate stop (-1: none).
        dwell: dwell times of the stops but the last.
        group, jay, curb_in, land: crossing: signal group, jaywalking, curb line, landing offset.
    """

    kind: int
    a: int
    side: float
    v: float
    stations: list[np.ndarray]
    lateral: list[np.ndarray | None]
    off: float = 0.0
    head: float = 0.0
    mid: int = -1
    dwell: tuple[float, ...] = ()
    group: int = -1
    jay: bool = False
    curb_in: float = 0.0
    land: float = 0.0


def _walk_plan(rng: np.random.Generator, config: SimConfig, roads: RoadMap, a: int, side: float,
               walk_len_s: float, start: tuple[float, bool, bool, bool, bool, float],
               total: float) -> _WalkPlan | None:
    """The remaining draws of one pedestrian of leg ``a``'s sidewalk on ``side`` (None: not built).

    ``total`` is the length of the leg's centre line.
    """
    v, toward, standing, crossing, jaywalk, sta = start
    sw = roads.sidewalk_m
    curb = float(roads.curb_m[a])
    if standing:
        off = curb + sw * (_uniform(rng, 0.05, 0.15) if rng.random() < 0.5
                           else _uniform(rng, 0.85, 0.95))
        head = _uniform(rng, -np.pi, np.pi)
        return _WalkPlan(0, a, side, v, [np.array([sta])], [None], off=off, head=head)
    # sidewalk "lanes" by direction (so that walkers rarely walk through each other)
    dir_sign = -1.0 if toward else 1.0
    lane_frac = (0.3 + 0.2 * rng.random()) if dir_sign * side > 0 else (0.5 + 0.2 * rng.random())
    off = curb + sw * lane_frac
    walk_m = v * walk_len_s
    end_max = min(total, LEG_LENGTH_M)
    if not crossing and not jaywalk:
        end = _clip(sta + dir_sign * walk_m, 0.0, end_max)
        if abs(end - sta) < 4.0:
            return None
        n = max(2, int(abs(end - sta) / _uniform(rng, 5.0, 9.0)) + 1)
        stations = _linspace(sta, end, n)
        lat = side * (off + rng.normal(0.0, 0.2, n))
        dwell_first = float(rng.exponential(2.0))
        mid = -1
        dwell_mid: tuple[float, ...] = ()
        if rng.random() < 0.35 and n > 2:
            mid = int(rng.integers(1, n - 1))
            dwell_mid = (_uniform(rng, 1.0, 8.0),)
        return _WalkPlan(1, a, side, v, [stations], [lat], mid=mid,
                         dwell=(dwell_first, *dwell_mid))
    # along the sidewalk to a crossing point, across the road (waiting at the curb), then on
    jay = jaywalk
    c_sta = sta + dir_sign * _uniform(rng, 5.0, 20.0) if jay else CROSSWALK_M
    if not 8.0 < c_sta < end_max - 30.0 and jay:
        return None
    toward_c = 1.0 if sta > c_sta else -1.0  # station decreases toward the crossing
    n = max(2, int(abs(sta - (c_sta + toward_c * 3.0)) / 7.0) + 1)
    app = _linspace(sta, c_sta + toward_c * 3.0, n)
    lat_app = side * (off + rng.normal(0.0, 0.2, n))
    curb_in = curb - (0.3 if jay else -0.3)
    land = -side * (curb + sw * _uniform(rng, 0.3, 0.7))
    away = 1.0 if rng.random() < 0.7 else -1.0
    if not jay:
        away = 1.0  # from the crosswalk at the junction edge, walk away from the junction
    far_sta = _clip(c_sta + away * walk_m, 0.0, end_max)
    m = max(2, int(abs(far_sta - c_sta) / 7.0) + 1)
    dep = _linspace(c_sta + away * 3.0, far_sta, m)
    lat_dep = -side * (abs(land) + rng.normal(0.0, 0.2, m))
    dwell = (float(rng.exponential(2.0)), 0.5 if not jay else _uniform(rng, 0.5, 4.0))
    return _WalkPlan(2, a, side, v, [app, np.array([c_sta]), dep], [lat_app, None, lat_dep],
                     dwell=dwell, group=-1 if jay else int(roads.group[a]), jay=jay,
                     curb_in=curb_in, land=land)


def _build_walks(roads: RoadMap, plans: list[_WalkPlan]) -> tuple[list[Curve], list[_WalkerRow]]:
    """The curves and stop tables of the planned walks (every pose of a leg in one call)."""
    # the poses of every station and the points beside them, leg by leg
    poses: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in plans]
    points: list[list[np.ndarray]] = [[] for _ in plans]
    for a in range(roads.legs):
        mine = [q for q, pl in enumerate(plans) if pl.a == a]
        if not mine:
            continue
        parts = [st for q in mine for st in plans[q].stations]
        lat_all = np.concatenate([np.zeros(len(st)) if lat is None else lat for q in mine
                                  for st, lat in zip(plans[q].stations, plans[q].lateral,
                                                     strict=True)])
        x, y, h = roads.direction(a, False).pose_at(np.concatenate(parts))
        beside = np.stack([x - lat_all * np.sin(h), y + lat_all * np.cos(h)], 1)
        at = 0
        for q in mine:
            for st, lat in zip(plans[q].stations, plans[q].lateral, strict=True):
                poses[q].append((x[at:at + len(st)], y[at:at + len(st)], h[at:at + len(st)]))
                if lat is not None:
                    points[q].append(beside[at:at + len(st)])
                at += len(st)
    # polylines of the walking pedestrians, in order
    pts_all: list[np.ndarray] = []
    flags_all: list[np.ndarray] = []
    extra: dict[int, tuple[int, float]] = {}  # plan -> (vertex of the crossing's stop, its length)
    for q, pl in enumerate(plans):
        if pl.kind == 0:
            continue
        pts = points[q]
        if pl.kind == 1:
            pts_all.append(pts[0])
            flags_all.append(np.zeros(len(pts[0]) - 1, np.int8))
            continue
        app, dep = pts
        cx, cy, ch = (float(v[0]) for v in poses[q][1])
        nrm = np.array([-np.sin(ch), np.cos(ch)])
        c = np.array([cx, cy])
        side = pl.side
        a_pt = c + side * (float(roads.curb_m[pl.a]) + 2.0) * nrm
        c1 = c + side * pl.curb_in * nrm
        c2 = c - side * pl.curb_in * nrm
        b_pt = c + pl.land * nrm
        walk = np.concatenate([app, a_pt[None], c1[None], c2[None], b_pt[None], dep])
        flags = np.zeros(len(walk) - 1, np.int8)
        i_c1 = len(app) + 1
        flags[i_c1] = 1  # c1 -> c2 is on the roadway
        flags[i_c1 - 1] = 1 if pl.jay else 0
        flags[i_c1 + 1] = 1 if pl.jay else 0
        pts_all.append(walk)
        flags_all.append(flags)
        extra[q] = (i_c1, float(np.linalg.norm(c2 - c1)))
    v_off = np.concatenate([[0], np.cumsum([len(p) for p in pts_all])]).astype(np.int64)
    walks, vertex_s = (rounded_polylines(np.concatenate(pts_all), v_off, 0.9,
                                         segment_flags=np.concatenate(flags_all))
                       if pts_all else ([], np.zeros(0)))
    # standing pedestrians: a half-metre piece at their spot
    stand = [q for q, pl in enumerate(plans) if pl.kind == 0]
    spots = []
    for q in stand:
        (x, y, h), = poses[q]
        off, side = plans[q].off, plans[q].side
        spots.append((float(x[0] - side * off * np.sin(h[0])),
                      float(y[0] + side * off * np.cos(h[0])), plans[q].head))
    spot_curves = chain_pieces(np.array([s[0] for s in spots]), np.array([s[1] for s in spots]),
                               np.array([s[2] for s in spots]), np.zeros(len(stand)),
                               np.full(len(stand), 0.5), np.zeros(len(stand), np.int8),
                               np.arange(len(stand) + 1)) if stand else []
    curves: list[Curve] = []
    rows: list[_WalkerRow] = []
    i_walk = i_stand = 0
    for q, pl in enumerate(plans):
        if pl.kind == 0:
            curves.append(spot_curves[i_stand])
            i_stand += 1
            rows.append((len(curves) - 1, [0.0], [FAR], [-1], [0.0], pl.v))
            continue
        curve = walks[i_walk]
        vs = vertex_s[v_off[i_walk]:v_off[i_walk + 1]]
        i_walk += 1
        curves.append(curve)
        if pl.kind == 1:
            stops = [0.0] + ([float(vs[pl.mid])] if pl.mid >= 0 else []) + [curve.total]
            dwell = [*pl.dwell, FAR]
            rows.append((len(curves) - 1, stops, dwell, [-1] * len(stops), [0.0] * len(stops),
                         pl.v))
        else:
            i_c1, v_cross = extra[q]
            rows.append((len(curves) - 1, [0.0, float(vs[i_c1]), curve.total], [*pl.dwell, FAR],
                         [-1, pl.group, -1], [0.0, v_cross, 0.0], pl.v))
    return curves, rows


def _finish_walkers(rng: np.random.Generator, config: SimConfig, curves: list[Curve],
                    rows: list[_WalkerRow], steps: int) -> Walkers:
    """Stop tables, groups and speed schedules of the built pedestrians."""
    p = len(rows)
    stop_s = np.full((p, _K_STOPS), FAR)
    dwell_s = np.full((p, _K_STOPS), FAR)
    wait_g = np.full((p, _K_STOPS), -1, np.int64)
    cross_s = np.zeros((p, _K_STOPS))
    for q, (_, st, dw, wg, cr, _) in enumerate(rows):
        m = len(st)
        stop_s[q, :m], dwell_s[q, :m], wait_g[q, :m], cross_s[q, :m] = st, dw, wg, cr
    curve_idx = np.array([r[0] for r in rows], np.int64)
    v_des = np.array([r[5] for r in rows])
    d0 = np.zeros(p)
    # groups: copies walking side by side (same timing, ~0.7 m beside)
    g = np.flatnonzero(rng.uniform(size=p) < config.group_prob)
    side_off = rng.choice(np.array([-1.0, 1.0]), len(g)) * rng.uniform(0.6, 0.8, len(g))
    ok = np.array([float(np.min(1.0 - curves[curve_idx[q]].k * o)) > 0.35
                   for q, o in zip(g, side_off, strict=True)], bool).reshape(-1)
    g, side_off = g[ok], side_off[ok]
    # each group member walks an exact parallel of the leader's walk (no lateral offset, so its
    # speed stays smooth through the curvature steps of corners)
    member_curve = []
    for q, o in zip(g, side_off, strict=True):
        curves.append(curves[curve_idx[q]].offset(float(o)))
        member_curve.append(len(curves) - 1)
    idx = np.concatenate([np.arange(p), g]).astype(np.int64)
    curve_idx = np.concatenate([curve_idx, np.array(member_curve, np.int64)])
    d0 = np.zeros(len(idx))
    m = len(idx)
    # preferred speed changes at random times (mean 2 s) by a factor in config.pedestrian_speed_factor
    n_chg = 2 + int(steps * config.dt_s / 2.0 * 2)
    factors = rng.uniform(*config.pedestrian_speed_factor, size=(n_chg, p))
    factors[0] = 1.0
    count = np.minimum(np.cumsum(rng.uniform(size=(steps, p)) < config.dt_s / 2.0, axis=0),
                       n_chg - 1)
    speed_factor = np.take_along_axis(factors, count, axis=0)
    return Walkers(curves=curves, curve=curve_idx, d0=d0, stop_s=stop_s[idx],
                   dwell_s=dwell_s[idx], wait_group=wait_g[idx], cross_m=cross_s[idx],
                   v_des=v_des[idx], speed_factor=np.ascontiguousarray(speed_factor[:, idx]),
                   a_up=rng.uniform(*config.pedestrian_accel_mps2, size=p)[idx],
                   b_down=rng.uniform(*config.pedestrian_accel_mps2, size=p)[idx],
                   length=rng.uniform(0.45, 1.0, m), width=rng.uniform(0.45, 0.9, m),
                   height=rng.uniform(1.5, 1.92, m))


