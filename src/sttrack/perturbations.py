"""Copies of a dataset with one thing changed, for the robustness experiment and the invariance tests.

Each function maps a :class:`~sttrack.data.io.Segment` to a new one (the input is not modified):

- :func:`rotate_vehicle_frame`: the ego's yaw changes by ``yaw_rad`` while the world stays put
  (DESIGN §7). Every vehicle-frame quantity ``q`` becomes ``R q`` with ``R`` the rotation by
  ``yaw_rad`` about z (box centres, speeds and accelerations; ``yaw_rad`` is added to the
  headings), and ``world_from_vehicle`` becomes ``world_from_vehicle @ R^-1``, so that
  ``world_from_vehicle' @ q' = world_from_vehicle @ q``: every object is where it was in the world.
- :func:`rotate_world`: the whole world turns by ``yaw_rad`` about the world origin
  (``world_from_vehicle' = R @ world_from_vehicle``); vehicle-frame tables are unchanged.
- :func:`without_appearance`, :func:`without_detector_motion`: the detector gave no embeddings /
  no velocity and acceleration (null columns, as in WOD prediction files).
- :func:`drop_frames`: a seeded ``fraction`` of the frames (never the first) is removed from the
  segment — poses, detections and labels — as if the sensor had skipped them; trackers see a
  longer time step there and metrics count the remaining frames.

:func:`variant` names these transforms (``yaw+35``, ``noapp``, ...) and :func:`derive_split`
writes a transformed copy of a whole dataset folder.

The simulator's diagnostic ``sim_`` columns are dropped from every copy (they would no longer
describe the copy, and nothing outside the simulator may read them).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.geometry.transforms import wrap_angle


def _rotation_2d(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def _rotate_table(table: BoxTable, yaw_rad: float) -> BoxTable:
    """Box centres, headings, speeds and accelerations of a vehicle-frame table turned by yaw."""
    r = _rotation_2d(yaw_rad)
    boxes = table.boxes.copy()
    boxes[:, 0:2] = table.boxes[:, 0:2] @ r.T
    boxes[:, 6] = wrap_angle(table.boxes[:, 6] + yaw_rad)
    return dataclasses.replace(table, boxes=boxes, speed=table.speed @ r.T,
                               accel=table.accel @ r.T, extra={})


def rotate_vehicle_frame(segment: Segment, yaw_rad: float) -> Segment:
    """The segment seen from an ego frame turned by ``yaw_rad`` about z (the world unchanged).

    Args:
        segment: a segment.
        yaw_rad: rotation of the vehicle-frame quantities (radians, counter-clockwise).

    Returns:
        The rotated copy (NaN speeds and accelerations stay NaN).
    """
    rot = np.eye(4)
    rot[:2, :2] = _rotation_2d(yaw_rad)
    vehicle_from_rotated = rot.T  # R^-1: rotated vehicle frame -> original vehicle frame
    labels = None if segment.labels is None else _rotate_table(segment.labels, yaw_rad)
    return dataclasses.replace(
        segment, world_from_vehicle=segment.world_from_vehicle @ vehicle_from_rotated,
        detections=_rotate_table(segment.detections, yaw_rad), labels=labels)


def rotate_world(segment: Segment, yaw_rad: float) -> Segment:
    """The segment in a world frame turned by ``yaw_rad`` about its origin (the ego's view unchanged).

    Args:
        segment: a segment.
        yaw_rad: rotation of the world (radians).

    Returns:
        The copy with rotated poses.
    """
    rot = np.eye(4)
    rot[:2, :2] = _rotation_2d(yaw_rad)
    labels = None if segment.labels is None else dataclasses.replace(segment.labels, extra={})
    return dataclasses.replace(segment, world_from_vehicle=rot @ segment.world_from_vehicle,
                               detections=dataclasses.replace(segment.detections, extra={}),
                               labels=labels)


def without_appearance(segment: Segment) -> Segment:
    """The segment with null appearance embeddings (every ``features`` row NaN)."""
    det = segment.detections
    features = None if det.features is None else np.full_like(det.features, np.nan)
    return dataclasses.replace(segment, detections=dataclasses.replace(det, features=features,
                                                                       extra={}))


def without_detector_motion(segment: Segment) -> Segment:
    """The segment with null detector velocity and acceleration (``speed_*``, ``accel_*``)."""
    det = segment.detections
    return dataclasses.replace(segment, detections=dataclasses.replace(
        det, speed=np.full_like(det.speed, np.nan), accel=np.full_like(det.accel, np.nan),
        extra={}))


def drop_frames(segment: Segment, fraction: float, seed: int = 0) -> Segment:
    """The segment without a seeded ``fraction`` of its frames (never the first).

    The frames are chosen from ``seed`` and the segment's name, so every segment drops its own
    frames and the same call gives the same copy.

    Args:
        segment: a segment.
        fraction: share of the frames to drop, in [0, 1).
        seed: seed of the choice.

    Returns:
        The copy without those frames' poses, detections and labels.
    """
    if not 0.0 <= fraction < 1.0:
        raise ValueError("fraction must be in [0, 1)")
    n = len(segment.timestamps_micros)
    digest = hashlib.sha256(f"{seed}:{segment.name}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    count = min(int(round(fraction * n)), max(n - 1, 0))
    keep = np.ones(n, bool)
    if count:
        keep[1 + rng.choice(n - 1, size=count, replace=False)] = False
    kept_ts = segment.timestamps_micros[keep]

    def rows(table: BoxTable) -> BoxTable:
        t = table.take(np.isin(table.timestamps_micros, kept_ts))
        return dataclasses.replace(t, extra={})

    return dataclasses.replace(
        segment, timestamps_micros=kept_ts, world_from_vehicle=segment.world_from_vehicle[keep],
        detections=rows(segment.detections),
        labels=None if segment.labels is None else rows(segment.labels))


VARIANT_HELP = ("yaw<+-degrees> (ego frame turned, e.g. yaw+35, yaw-120), noapp (no appearance "
                "features), nomotion (no detector motion), drop<percent> (e.g. drop10)")


def variant(name: str) -> Callable[[Segment], Segment]:
    """The segment transform a variant name stands for (see :data:`VARIANT_HELP`).

    Raises:
        ValueError: an unknown or malformed name.
    """
    if name == "noapp":
        return without_appearance
    if name == "nomotion":
        return without_detector_motion
    try:
        if name.startswith("yaw") and name[3:4] in ("+", "-"):
            yaw = np.radians(float(name[3:]))
            return lambda s: rotate_vehicle_frame(s, yaw)
        if name.startswith("drop"):
            fraction = float(name[4:]) / 100.0
            if 0.0 <= fraction < 1.0:
                return lambda s: drop_frames(s, fraction)
    except ValueError:
        pass
    raise ValueError(f"unknown dataset variant {name!r}; use {VARIANT_HELP}")


def derive_split(source: str | Path, out: str | Path, name: str) -> None:
    """Writes the variant ``name`` of every segment of the dataset folder ``source`` to ``out``.

    Args:
        source: a dataset folder.
        out: the folder to write (segment files are written atomically, one by one).
        name: the variant (see :data:`VARIANT_HELP`).
    """
    transform = variant(name)
    src, dst = DatasetFolder(source), DatasetFolder(out)
    for segment in src.segment_names():
        dst.write_segment(transform(src.read_segment(segment)))
