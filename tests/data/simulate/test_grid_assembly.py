"""The vehicle-frame grid of ``simulate_segment`` gives the bits of the numpy assembly it replaced.

``core._vehicle_frame_grid`` reads the moving vehicles' states, the parked vehicles and the
pedestrians' states at their columns and writes the vehicle-frame boxes, centres and motion in one
pass. The reference is the numpy code before it (commit 1812491): the concatenated map-frame state,
``_rotate`` of the offsets and the motion (``core._rotate`` then), the wrapped heading. The
compiled ``wrap_angle`` (``detector._wrap_angle``, used here and by the detector) is pinned to the
numpy one.
"""

from __future__ import annotations

import numpy as np

from sttrack.data.simulate import core
from sttrack.data.simulate.detector import _wrap_column
from sttrack.geometry.transforms import wrap_angle


def _rotate(yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotates (T, A, 2) vectors by -yaw (T,) (map frame -> vehicle frame): ``core._rotate``."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def test_vehicle_frame_grid_is_the_numpy_assembly():
    rng = np.random.default_rng(41)
    frames, n_veh, n_park, n_ped = 50, 30, 12, 20
    veh = rng.normal(0.0, 80.0, (frames, n_veh, 7))
    veh[..., 2] = rng.uniform(-40.0, 40.0, (frames, n_veh))  # unwrapped headings
    veh[:, 3, 3:] = 0.0  # a vehicle at rest
    ped = rng.normal(0.0, 60.0, (frames, n_ped, 7))
    park_xy = rng.normal(0.0, 90.0, (n_park, 2))
    park_h = rng.uniform(-np.pi, np.pi, n_park)
    ego = veh[:, 0]
    ego_yaw = ego[:, 2]  # a strided view, as in simulate_segment
    ex, ey = np.ascontiguousarray(ego[:, 0]), np.ascontiguousarray(ego[:, 1])
    near_veh = rng.uniform(size=n_veh - 1) < 0.7
    near_park = rng.uniform(size=n_park) < 0.6
    near_ped = rng.uniform(size=n_ped) < 0.8
    sizes_all = rng.uniform(0.4, 12.0, (n_veh - 1 + n_park + n_ped, 3))
    near = np.concatenate([near_veh, near_park, near_ped])
    sizes = sizes_all[near]

    static_state = np.zeros((frames, int(near_park.sum()), 7))
    static_state[:, :, 0:2] = park_xy[near_park][None]
    static_state[:, :, 2] = park_h[near_park][None]
    state = np.concatenate([veh[:, 1:][:, near_veh], static_state, ped[:, near_ped]], axis=1)
    rel = state[..., :2] - ego[:, None, :2]
    xy_v = _rotate(ego_yaw, rel)
    want = np.empty((frames, len(sizes), 7))
    want[..., 0:2] = xy_v
    want[..., 2] = 0.5 * sizes[None, :, 2]
    want[..., 3:6] = sizes[None]
    want[..., 6] = wrap_angle(state[..., 2] - ego_yaw[:, None])
    speed = _rotate(ego_yaw, state[..., 3:5])
    accel = _rotate(ego_yaw, state[..., 5:7])

    boxes, got_xy, got_speed, got_accel = core._vehicle_frame_grid(
        veh, np.flatnonzero(near_veh) + 1, park_xy, park_h, np.flatnonzero(near_park), ped,
        np.flatnonzero(near_ped), ex, ey, np.cos(ego_yaw), np.sin(ego_yaw),
        np.ascontiguousarray(ego_yaw), sizes)
    assert boxes.tobytes() == want.tobytes()
    assert got_xy.tobytes() == xy_v.tobytes()
    assert got_speed.tobytes() == speed.tobytes()
    assert got_accel.tobytes() == accel.tobytes()
    # signed zeros of the objects at rest (parked: c * 0 + s * 0 with s < 0 is -0 or +0)
    assert np.signbit(speed[:, near_veh.sum():near_veh.sum() + near_park.sum()]).any()


def test_compiled_wrap_angle_is_wrap_angle():
    rng = np.random.default_rng(42)
    a = np.concatenate([
        rng.uniform(-60.0, 60.0, 200000), rng.normal(0.0, 1e-12, 2000),
        np.arange(-30, 31) * np.pi, np.arange(-30, 31) * np.pi + 1e-15,
        np.nextafter(np.arange(-30, 31) * np.pi, 0.0), rng.uniform(-1e7, 1e7, 2000),
        [0.0, -0.0, np.pi, -np.pi, 2 * np.pi, 5e-324, -5e-324, 1e300, -1e300],
        # just below -pi: np.mod returns 2 pi there, folded back to -pi
        np.nextafter(-np.pi - 2 * np.pi * np.arange(5), -np.inf)])
    col = np.zeros((len(a), 3))
    col[:, 1] = a
    _wrap_column(col, 1)
    assert col[:, 1].tobytes() == wrap_angle(a).tobytes()
    assert (wrap_angle(a) != a).sum() > 100000
