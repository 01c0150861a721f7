"""The world's scalar shortcuts are numpy's own results: ``world._uniform``, ``_clip``, ``_linspace``.

The pedestrians' draws call ``rng.random()`` where they called ``rng.uniform(lo, hi)`` (numpy
computes ``lo + (hi - lo) * next_double``, and ``random`` returns that ``next_double``), clip with
Python comparisons and build their station grids without ``np.linspace``'s checks. A numpy that
draws or rounds differently fails these tests before it moves a simulated bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from sttrack.data.simulate import world


def test_uniform_is_generator_uniform_bit_for_bit_and_draw_for_draw():
    bounds = [(0.9, 1.7), (0.0, 1.0), (-np.pi, np.pi), (5.0, 9.0), (26.0, 60.0), (0.0, 313.7),
              (0.05, 0.15), (20.0, 20.0)]
    ours, theirs = np.random.default_rng(51), np.random.default_rng(51)
    for _ in range(3000):
        for lo, hi in bounds:
            a, b = world._uniform(ours, lo, hi), theirs.uniform(lo, hi)
            assert type(a) is type(b) and np.float64(a).tobytes() == np.float64(b).tobytes()
    assert ours.random() == theirs.random()  # the streams are still in step
    # and rng.uniform() is rng.random()
    ours, theirs = np.random.default_rng(52), np.random.default_rng(52)
    assert [ours.random() for _ in range(1000)] == [theirs.uniform() for _ in range(1000)]
    with pytest.raises(ValueError, match="high - low < 0"):
        theirs.uniform(3.0, -2.0)
    with pytest.raises(ValueError, match="high - low < 0"):
        world._uniform(ours, 3.0, -2.0)


def test_clip_is_np_clip_of_a_float():
    rng = np.random.default_rng(53)
    xs = [0.0, -0.0, 1.0, -1.0, 3.0, 313.7, np.nan, np.inf, -np.inf, *rng.normal(0.0, 200.0, 300)]
    for x in xs:
        for lo, hi in ((0.0, 313.7), (-0.0, 3.0), (0.0, 0.0), (-1.0, 1.0)):
            want = float(np.clip(x, lo, hi))
            assert np.float64(world._clip(float(x), lo, hi)).tobytes() == np.float64(want).tobytes()


def test_linspace_is_np_linspace():
    rng = np.random.default_rng(54)
    for _ in range(3000):
        a, b = (float(v) for v in rng.uniform(-300.0, 300.0, 2) * rng.choice([1.0, 0.0], 2,
                                                                              p=[0.9, 0.1]))
        if rng.uniform() < 0.05:
            b = a  # a zero step: numpy's other branch
        n = int(rng.integers(2, 60))
        assert world._linspace(a, b, n).tobytes() == np.linspace(a, b, n).tobytes()
    assert world._linspace(-0.0, -0.0, 3).tobytes() == np.linspace(-0.0, -0.0, 3).tobytes()
