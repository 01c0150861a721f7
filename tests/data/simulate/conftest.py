"""Small simulated segments shared by the simulator tests (module-scoped: simulating costs time)."""

from __future__ import annotations

import pytest

from sttrack.data.simulate import SimConfig, scene_seed, simulate_segment


@pytest.fixture(scope="session")
def strong_segments():
    """Three 80-frame segments of the strong profile."""
    cfg = SimConfig.for_profile("strong", frames=80)
    return [simulate_segment(f"t{i}", scene_seed(7, i), cfg) for i in range(3)]


@pytest.fixture(scope="session")
def weak_segments():
    """The same scenes seen by the weak detector."""
    cfg = SimConfig.for_profile("weak", frames=80)
    return [simulate_segment(f"t{i}", scene_seed(7, i), cfg) for i in range(3)]
