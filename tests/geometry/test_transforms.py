from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sttrack.geometry.transforms import (
    inverse_pose,
    make_pose,
    pose_yaw,
    rotate_vectors_2d,
    transform_boxes,
    transform_points,
    wrap_angle,
)

finite = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        pytest.param(0.0, 0.0, id="zero"),
        pytest.param(np.pi, -np.pi, id="pi wraps to -pi"),
        pytest.param(-np.pi, -np.pi, id="-pi stays"),
        pytest.param(3 * np.pi / 2, -np.pi / 2, id="3pi/2"),
        pytest.param(-1e-18, -1e-18, id="tiny negative stays in range"),
    ],
)
def test_wrap_angle(angle, expected):
    out = float(wrap_angle(angle))
    assert -np.pi <= out < np.pi
    assert out == pytest.approx(expected, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(x=finite, y=finite, yaw=angle, px=finite, py=finite)
def test_pose_inverse_round_trip(x, y, yaw, px, py):
    pose = make_pose(x, y, yaw, z_m=1.5)
    np.testing.assert_allclose(inverse_pose(pose) @ pose, np.eye(4), atol=1e-9)
    points = np.array([[px, py, 0.3]])
    back = transform_points(inverse_pose(pose), transform_points(pose, points))
    np.testing.assert_allclose(back, points, atol=1e-6)
    assert float(pose_yaw(pose)) == pytest.approx(float(wrap_angle(yaw)), abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(x=finite, y=finite, yaw=angle, heading=angle)
def test_box_round_trip_keeps_size_and_wraps_heading(x, y, yaw, heading):
    pose = make_pose(x, y, yaw)
    boxes = np.array([[3.0, -2.0, 1.0, 4.5, 2.0, 1.7, heading]])
    world = transform_boxes(pose, boxes)
    np.testing.assert_array_equal(world[:, 3:6], boxes[:, 3:6])
    assert -np.pi <= world[0, 6] < np.pi
    back = transform_boxes(inverse_pose(pose), world)
    np.testing.assert_allclose(back[:, :6], boxes[:, :6], atol=1e-6)
    assert float(wrap_angle(back[0, 6] - heading)) == pytest.approx(0.0, abs=1e-9)


def test_velocity_rotation_between_frames():
    # An object moving north at 5 m/s, seen from an ego facing east (yaw 0) and facing north.
    v_world = np.array([[0.0, 5.0]])
    east = make_pose(10.0, 0.0, 0.0)
    north = make_pose(-3.0, 7.0, np.pi / 2)
    v_east = rotate_vectors_2d(inverse_pose(east), v_world)
    v_north = rotate_vectors_2d(inverse_pose(north), v_world)
    np.testing.assert_allclose(v_east, [[0.0, 5.0]], atol=1e-12)  # to the ego's left
    np.testing.assert_allclose(v_north, [[5.0, 0.0]], atol=1e-12)  # straight ahead
    # From one vehicle frame to the other: north_from_east = inverse(north) @ east.
    np.testing.assert_allclose(rotate_vectors_2d(inverse_pose(north) @ east, v_east), v_north,
                               atol=1e-12)
    # Translation never affects a velocity.
    np.testing.assert_allclose(rotate_vectors_2d(make_pose(100.0, -50.0, 0.0), v_east), v_east)


def test_empty_boxes():
    assert transform_boxes(np.eye(4), np.zeros((0, 7))).shape == (0, 7)
