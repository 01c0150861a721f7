"""What a replay shows: one segment's frames, its tables and each tracker's evaluation events.

A :class:`Scene` is built once per segment and written both as the HTML replay
(:mod:`sttrack.view.html`) and as the MCAP file (:mod:`sttrack.view.mcap_writer`). The events are
computed on the whole segment (the matching memory runs from the first frame) and then cut to the
shown frame range, so a replay of frames 100:150 shows the same id switches as the full one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from sttrack.data.io import BoxTable, Segment
from sttrack.errors import InputError
from sttrack.geometry.transforms import wrap_angle
from sttrack.metrics.config import EvalConfig
from sttrack.view.events import SegmentEvents, segment_events


@dataclasses.dataclass(frozen=True, eq=False)
class TrackerLayer:
    """One tracker's output on the shown frames.

    Attributes:
        name: the tracker's name (``--tracks NAME=...``).
        tracks: its rows on the shown frames (vehicle frame of each timestamp).
        events: its evaluation decisions, row-aligned with ``tracks`` (``track_gt`` indexes the
            scene's ``labels``); ``None`` without labels.
    """

    name: str
    tracks: BoxTable
    events: SegmentEvents | None


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """One segment cut to a frame range, with every layer of the replay.

    Attributes:
        segment: segment name.
        frame_indices: (F,) 0-based indices of the shown frames in the segment.
        timestamps_micros: (F,) their timestamps.
        world_from_vehicle: (F, 4, 4) ego poses.
        labels: ground truth on the shown frames, ``None`` for unlabeled data.
        detections: detections on the shown frames.
        trackers: one layer per tracks folder, in the order given.
        level: difficulty level of the events.
    """

    segment: str
    frame_indices: np.ndarray
    timestamps_micros: np.ndarray
    world_from_vehicle: np.ndarray
    labels: BoxTable | None
    detections: BoxTable
    trackers: list[TrackerLayer]
    level: int

    @property
    def num_frames(self) -> int:
        """Number of shown frames F."""
        return len(self.timestamps_micros)

    def frame_offsets(self, table: BoxTable) -> np.ndarray:
        """(F + 1,) row offsets of each shown frame in one of the scene's tables."""
        return table.frame_bounds(self.timestamps_micros)


def parse_frame_range(text: str | None) -> tuple[int | None, int | None]:
    """Parses ``A:B`` (0-based frame indices, B excluded, either side optional) or ``A``.

    Raises:
        InputError: naming ``--frames`` when the text is not of that form.
    """
    if text is None or text.strip() in ("", ":"):
        return None, None
    parts = text.split(":")
    try:
        if len(parts) == 1:
            a = int(parts[0])
            return a, a + 1
        if len(parts) == 2:
            return (int(parts[0]) if parts[0].strip() else None,
                    int(parts[1]) if parts[1].strip() else None)
    except ValueError:
        pass
    raise InputError(f"frame range {text!r} is not A:B (0-based frame indices, B excluded)",
                     path="--frames")


def frame_slice(n_frames: int, frames: tuple[int | None, int | None], segment: str) -> slice:
    """The shown frames of a segment of ``n_frames`` frames.

    Raises:
        InputError: naming ``--frames`` and the segment when the range holds no frame.
    """
    start, stop = frames
    idx = np.arange(n_frames)[slice(start, stop)]
    if len(idx) == 0:
        a = "" if start is None else start
        b = "" if stop is None else stop
        raise InputError(f"frame range {a}:{b} is empty for segment {segment!r}, which has "
                         f"{n_frames} frames (0:{n_frames})", path="--frames")
    return slice(int(idx[0]), int(idx[-1]) + 1)


def _rows(table: BoxTable, frame_ts: np.ndarray, keep: slice) -> slice:
    bounds = table.frame_bounds(frame_ts)
    return slice(int(bounds[keep.start]), int(bounds[keep.stop]))


def build_scene(segment: Segment, tracks: Mapping[str, BoxTable], *,
                frames: tuple[int | None, int | None] = (None, None),
                cutoffs: Mapping[str, Mapping[str, float]] | None = None, level: int = 2,
                config: EvalConfig | None = None) -> Scene:
    """Cuts a segment and its tracks to a frame range and computes each tracker's events.

    Args:
        segment: the segment (with labels for events).
        tracks: per tracker name, its tracks table of this segment (rows at its frames).
        frames: ``(start, stop)`` frame indices, Python slice semantics.
        cutoffs: per tracker name, per class key, the score cutoff of its events (MOTA's best
            over the evaluated folder); a tracker missing here gets its best cutoff on this
            segment alone.
        level: difficulty level of the events.
        config: evaluation thresholds.

    Returns:
        The scene.

    Raises:
        InputError: an empty frame range (naming ``--frames`` and the segment).
    """
    keep = frame_slice(len(segment), frames, segment.name)
    ts_all = segment.timestamps_micros
    trackers = []
    labels = None
    if segment.labels is not None:
        lab_rows = _rows(segment.labels, ts_all, keep)
        labels = segment.labels.take(lab_rows)
    for name, table in tracks.items():
        rows = _rows(table, ts_all, keep)
        events = None
        if segment.labels is not None:
            cut = dict(cutoffs[name]) if cutoffs is not None and name in cutoffs else \
                segment_best_cutoffs(segment, table, level=level, config=config)
            full = segment_events(segment.labels, table, ts_all, cut, level=level, config=config)
            g0 = lab_rows.start
            track_gt = full.track_gt[rows]
            events = SegmentEvents(
                gt_status=full.gt_status[lab_rows], track_status=full.track_status[rows],
                track_gt=np.where(track_gt >= 0, track_gt - g0, -1),
                mismatches=full.mismatches[rows], cutoffs=full.cutoffs)
        trackers.append(TrackerLayer(name, table.take(rows), events))
    return Scene(
        segment=segment.name,
        frame_indices=np.arange(keep.start, keep.stop),
        timestamps_micros=ts_all[keep],
        world_from_vehicle=segment.world_from_vehicle[keep],
        labels=labels,
        detections=segment.detections.take(_rows(segment.detections, ts_all, keep)),
        trackers=trackers,
        level=level,
    )


def segment_best_cutoffs(segment: Segment, tracks: BoxTable, *, level: int = 2,
                         config: EvalConfig | None = None) -> dict[str, float]:
    """Per class key, MOTA's best score cutoff of one tracks table on one labelled segment."""
    from sttrack.metrics import evaluate
    from sttrack.metrics.config import CLASS_KEYS

    assert segment.labels is not None
    result = evaluate({segment.name: segment.labels}, {segment.name: tracks}, level=level,
                      config=config, identity=False)
    return dict(zip(CLASS_KEYS, result.best_cutoffs(), strict=True))


def world_rows(scene: Scene, table: BoxTable) -> dict[str, np.ndarray]:
    """A table's boxes and motion in the world frame (bird's-eye view).

    Args:
        scene: the scene the table belongs to.
        table: one of its tables (R rows).

    Returns:
        ``xy`` (R, 2) centres, ``yaw`` (R,) headings, ``speed`` (R, 2) and ``accel`` (R, 2)
        ground-relative motion along the world axes (NaN where null).
    """
    off = scene.frame_offsets(table)
    frame_of_row = np.repeat(np.arange(scene.num_frames), np.diff(off))
    pose = scene.world_from_vehicle[frame_of_row]
    yaw = np.arctan2(pose[:, 1, 0], pose[:, 0, 0])
    # Motion lives on the ground plane: only the ego's yaw re-expresses it (as rotate_vectors_2d).
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)
    xy = np.einsum("rij,rj->ri", pose[:, :3, :3], table.boxes[:, :3])[:, :2] + pose[:, :2, 3]
    return {
        "xy": xy,
        "yaw": wrap_angle(table.boxes[:, 6] + yaw),
        "speed": np.einsum("rij,rj->ri", rot, table.speed),
        "accel": np.einsum("rij,rj->ri", rot, table.accel),
    }
