"""Rigid transforms of boxes, positions, velocities and accelerations between frames.

A pose ``world_from_vehicle`` is a ``(4, 4)`` homogeneous SE(3) matrix mapping vehicle-frame points
to world-frame points: ``p_world = R @ p_vehicle + t``. Boxes are yawed about z only (as in WOD), so
a box's heading changes by the yaw of ``R``. Velocities and accelerations of objects are
ground-relative vectors; changing the frame they are *expressed* in is a rotation only
(``v_world = R[:2, :2] @ v_vehicle``) — the ego's own motion never enters, because the labels
already hold motion relative to the ground (DESIGN §3).
"""

from __future__ import annotations

import numpy as np

from sttrack.types import FloatArray


def wrap_angle(angle_rad: FloatArray | float) -> FloatArray:
    """Wraps angles to [-pi, pi).

    Args:
        angle_rad: (...) angles in radians.

    Returns:
        (...) the same angles in [-pi, pi).
    """
    a = np.asarray(angle_rad, dtype=np.float64)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    # np.mod can return 2*pi for tiny negative inputs; fold that back into range.
    return np.where(wrapped >= np.pi, wrapped - 2.0 * np.pi, wrapped)


def inverse_pose(a_from_b: FloatArray) -> FloatArray:
    """Inverts rigid transforms.

    Args:
        a_from_b: (..., 4, 4) SE(3) matrices.

    Returns:
        (..., 4, 4) ``b_from_a``.
    """
    rot = a_from_b[..., :3, :3]
    trans = a_from_b[..., :3, 3]
    rot_t = np.swapaxes(rot, -1, -2)
    out = np.zeros_like(a_from_b)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, trans)
    out[..., 3, 3] = 1.0
    return out


def pose_yaw(a_from_b: FloatArray) -> FloatArray:
    """Yaw (rotation about z) of rigid transforms, in radians.

    Args:
        a_from_b: (..., 4, 4) SE(3) matrices.

    Returns:
        (...) yaw angles.
    """
    return np.arctan2(a_from_b[..., 1, 0], a_from_b[..., 0, 0])


def make_pose(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> FloatArray:
    """Builds a ground-plane SE(3) pose (yaw about z, then translation).

    Returns:
        (4, 4) ``world_from_vehicle``.
    """
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = [x_m, y_m, z_m]
    return pose


def transform_points(a_from_b: FloatArray, points_b: FloatArray) -> FloatArray:
    """Maps points from frame b to frame a.

    Args:
        a_from_b: (4, 4) pose.
        points_b: (N, 3) points in frame b.

    Returns:
        (N, 3) points in frame a.
    """
    return points_b @ a_from_b[:3, :3].T + a_from_b[:3, 3]


def rotate_vectors_2d(a_from_b: FloatArray, vectors_b: FloatArray) -> FloatArray:
    """Re-expresses ground-plane vectors (velocities, accelerations) of frame b in frame a.

    Only the yaw of the pose acts on them (boxes and motion live on the ground plane).

    Args:
        a_from_b: (4, 4) pose.
        vectors_b: (N, 2) vectors along frame b's x, y axes.

    Returns:
        (N, 2) the same vectors along frame a's axes.
    """
    yaw = pose_yaw(a_from_b)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    return vectors_b @ rot.T


def transform_boxes(a_from_b: FloatArray, boxes_b: FloatArray) -> FloatArray:
    """Maps boxes from frame b to frame a: centres are transformed, headings rotated by yaw.

    Args:
        a_from_b: (4, 4) pose.
        boxes_b: (N, 7) boxes in frame b.

    Returns:
        (N, 7) boxes in frame a, headings in [-pi, pi).
    """
    out = np.array(boxes_b, dtype=np.float64, copy=True)
    if len(out) == 0:
        return out.reshape(0, 7)
    out[:, :3] = transform_points(a_from_b, out[:, :3])
    out[:, 6] = wrap_angle(out[:, 6] + pose_yaw(a_from_b))
    return out
