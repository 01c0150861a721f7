"""The online tracking framework shared by every tracker: protocol, registry, ego motion, runner.

Every tracker (``kf``, ``state-head``, ``stt``) is an object with two methods::

    reset() -> None                     # forget every track; the id counter restarts
    step(frame: Frame) -> BoxTable      # consume one frame, return its confirmed tracks

``step`` receives the frames of one segment in timestamp order and returns a TRACKS-kind
:class:`~sttrack.data.io.BoxTable` whose rows are the frame's confirmed tracks: boxes, speed and
acceleration in the **vehicle frame of that frame** (DESIGN §3), ground-relative motion, and
``object_ids`` owned by the tracker instance (unique within a segment; :meth:`reset` between
segments). The runner (:func:`track_segment`, :func:`track_folder`) calls ``reset`` before each
segment.

How another tracker plugs in:

1. Track in the **world frame**: :func:`detections_in_world` maps a frame's detections (boxes,
   detector speed and acceleration) into the world frame with the frame's ``world_from_vehicle``;
   after the update, :func:`tracks_table` maps world-frame track states back into the vehicle
   frame and builds the output table. Ego motion thus never enters the motion model.
2. Keep the track life cycle in a :class:`sttrack.tracking.lifecycle.Lifecycle` (birth score,
   min hits, max age with coasting, score decay, confirmed-only output, instance-owned ids);
   keep the tracker's own per-track arrays aligned with it (``Lifecycle.compact`` returns the
   mask to apply to them).
3. Associate with :func:`sttrack.tracking.association.assign` (class-gated Hungarian on a cost
   matrix with a gate).
4. Register the tracker: add ``name -> "module:attr"`` to :data:`TRACKERS` (or call
   :func:`register_tracker`). ``attr`` is a class or factory; :func:`build_tracker` calls
   ``attr.build(config_path=..., checkpoint=...)`` when it has a ``build`` attribute, else
   ``attr(config_path=..., checkpoint=...)``. Registration is a string so that importing the
   framework never imports torch.

:func:`check_frame_order` and :func:`valid_detections` implement the shared input rules: frames
must have strictly increasing timestamps within a segment (else :class:`InputError`); detections
with non-finite boxes or non-positive sizes, and types that are not tracked (unknown, sign), are
ignored.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from sttrack.data.io import BoxTable, DatasetFolder, Frame, Segment, write_table
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.types import TRACKED_TYPES, BoolArray, FloatArray


@runtime_checkable
class Tracker(Protocol):
    """An online 3D multi-object tracker (see the module docstring for the contract)."""

    def reset(self) -> None:
        """Forgets every track and restarts the id counter (called before each segment)."""

    def step(self, frame: Frame) -> BoxTable:
        """Consumes one frame and returns its confirmed tracks (TRACKS kind, vehicle frame)."""


TRACKERS: dict[str, str] = {
    "kf": "sttrack.tracking.kalman:KalmanTracker",
    "state-head": "sttrack.tracking.state_head:StateHeadTracker",
    "stt": "sttrack.tracking.stt:STTTracker",
}
"""Registered trackers: name -> ``"module:attr"`` (imported on first use)."""


def register_tracker(name: str, target: str) -> None:
    """Registers (or replaces) a tracker.

    Args:
        name: the name used by ``sttrack track --tracker``.
        target: ``"module:attr"``; see the module docstring for what ``attr`` must accept.
    """
    if ":" not in target:
        raise ValueError(f"tracker target {target!r} must look like 'module:attr'")
    TRACKERS[name] = target


def build_tracker(
    name: str, config_path: Path | None = None, checkpoint: Path | None = None
) -> Tracker:
    """Builds a registered tracker.

    Args:
        name: registered name (``kf``, ``state-head``, ``stt``, ...).
        config_path: TOML config (default: the tracker's shipped config).
        checkpoint: model checkpoint, for learned trackers (default: the shipped one).

    Returns:
        A fresh tracker.

    Raises:
        InputError: unknown name, or a bad config / checkpoint file.
    """
    if name not in TRACKERS:
        raise InputError(f"unknown tracker {name!r}; known: {', '.join(sorted(TRACKERS))}")
    module_name, attr = TRACKERS[name].split(":", 1)
    factory: Any = getattr(importlib.import_module(module_name), attr)
    config_path = None if config_path is None else Path(config_path)
    checkpoint = None if checkpoint is None else Path(checkpoint)
    builder: Callable[..., Tracker] = getattr(factory, "build", factory)
    tracker = builder(config_path=config_path, checkpoint=checkpoint)
    return tracker


# ---------------------------------------------------------------------------------------------
# Input rules and ego-motion compensation


def check_frame_order(previous_micros: int | None, frame: Frame) -> None:
    """Raises if a frame does not come strictly after the previous one of its segment.

    Args:
        previous_micros: timestamp of the previous frame, ``None`` at the start of a segment.
        frame: the new frame.

    Raises:
        InputError: timestamps going backwards or repeating (call ``reset`` between segments).
    """
    if previous_micros is not None and frame.timestamp_micros <= previous_micros:
        raise InputError(
            f"frame {frame.index} has timestamp {frame.timestamp_micros} <= previous frame's "
            f"{previous_micros}; frames must be strictly increasing in time (reset() between "
            "segments)",
            path=frame.segment,
            column="timestamp_micros",
            row=frame.index,
        )


_TRACKED_LUT = np.zeros(256, bool)
_TRACKED_LUT[[int(t) for t in TRACKED_TYPES]] = True


def valid_detections(detections: BoxTable) -> BoolArray:
    """Which detections a tracker uses.

    Args:
        detections: one frame's detections, N rows.

    Returns:
        (N,) bool: finite box with positive sizes, finite score, and a tracked type
        (vehicle, pedestrian, cyclist).
    """
    boxes = detections.boxes
    ok = np.isfinite(boxes).all(axis=1) & (boxes[:, 3:6] > 0).all(axis=1)
    ok &= _TRACKED_LUT[detections.types.astype(np.uint8)]
    if detections.scores is not None:
        ok &= np.isfinite(detections.scores)
    return ok  # type: ignore[no-any-return]


@dataclasses.dataclass(frozen=True, eq=False)
class WorldDetections:
    """One frame's usable detections in the world frame (struct-of-arrays, N rows).

    Attributes:
        boxes: (N, 7) world-frame boxes (heading is the world yaw).
        types: (N,) int8 object types.
        scores: (N,) float64 detector scores.
        speed: (N, 2) detector velocity estimate along world axes; NaN where null.
        accel: (N, 2) detector acceleration estimate along world axes; NaN where null.
        features: (N, F) float32 embeddings (NaN rows where null).
        index: (N,) rows of the frame's detection table these come from.
    """

    boxes: FloatArray
    types: np.ndarray
    scores: FloatArray
    speed: FloatArray
    accel: FloatArray
    features: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return len(self.boxes)


def detections_in_world(frame: Frame) -> WorldDetections:
    """Maps a frame's usable detections (see :func:`valid_detections`) into the world frame.

    Args:
        frame: the frame; its ``world_from_vehicle`` gives the ego pose.

    Returns:
        The detections, world frame.
    """
    det = frame.detections
    ok = valid_detections(det)
    n = len(det)
    every = bool(ok.all())
    index = np.arange(n) if every else np.flatnonzero(ok)
    take: np.ndarray | slice = slice(None) if every else index  # a slice copies nothing
    pose = frame.world_from_vehicle
    feats = det.features if det.features is not None else np.zeros((n, 0), np.float32)
    scores = det.scores if det.scores is not None else np.ones(n, np.float32)
    rot, yaw = _yaw_rotation(pose)
    boxes = det.boxes[take]
    world = boxes.copy()
    world[:, :3] = boxes[:, :3] @ pose[:3, :3].T + pose[:3, 3]
    world[:, 6] = _wrap_in_place(boxes[:, 6] + yaw)
    return WorldDetections(
        boxes=world,
        types=det.types[take],
        scores=scores[take].astype(np.float64),
        speed=det.speed[take] @ rot.T,
        accel=det.accel[take] @ rot.T,
        features=feats[take],
        index=index,
    )


def _yaw_rotation(a_from_b: FloatArray) -> tuple[FloatArray, float]:
    """(2, 2) rotation by the yaw of a pose (what ``rotate_vectors_2d`` applies), and the yaw."""
    yaw = math.atan2(a_from_b[1, 0], a_from_b[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]]), yaw


def _wrap_in_place(angle_rad: FloatArray) -> FloatArray:
    """Wraps to [-pi, pi) like ``wrap_angle``, in place (one pass, the edge fixed after)."""
    np.remainder(angle_rad + np.pi, 2.0 * np.pi, out=angle_rad)
    angle_rad -= np.pi
    angle_rad[angle_rad >= np.pi] -= 2.0 * np.pi
    return angle_rad


def tracks_table(
    frame: Frame,
    object_ids: np.ndarray,
    types: np.ndarray,
    boxes_world: FloatArray,
    scores: np.ndarray,
    speed_world: FloatArray,
    accel_world: FloatArray,
) -> BoxTable:
    """Builds a frame's output tracks table, mapping world-frame states into the vehicle frame.

    Args:
        frame: the frame (timestamp and ego pose).
        object_ids: (M,) str track ids.
        types: (M,) object types.
        boxes_world: (M, 7) world-frame boxes.
        scores: (M,) track scores in [0, 1].
        speed_world: (M, 2) ground-relative velocity along world axes.
        accel_world: (M, 2) ground-relative acceleration along world axes.

    Returns:
        TRACKS-kind table of M rows in the vehicle frame of ``frame``.
    """
    m = len(boxes_world)
    pose = frame.world_from_vehicle
    rot_t = pose[:3, :3].T  # vehicle_from_world: x_v = R^T (x_w - t)
    rot, yaw = _yaw_rotation(rot_t)  # the yaw of vehicle_from_world, as transform_boxes takes it
    boxes = np.array(boxes_world, dtype=np.float64).reshape(m, 7)
    boxes[:, :3] = (boxes[:, :3] - pose[:3, 3]) @ rot_t.T
    boxes[:, 6] = _wrap_in_place(boxes[:, 6] + yaw)
    # Built directly (not via from_columns): every row has the same timestamp, dtypes are known.
    return BoxTable(
        timestamps_micros=np.full(m, frame.timestamp_micros, np.int64),
        boxes=boxes,
        types=np.asarray(types, np.int8).reshape(m),
        speed=np.asarray(speed_world, np.float64).reshape(m, 2) @ rot.T,
        accel=np.asarray(accel_world, np.float64).reshape(m, 2) @ rot.T,
        object_ids=np.asarray(object_ids, dtype=object).reshape(m),
        scores=np.clip(np.asarray(scores, np.float32), 0.0, 1.0).reshape(m),
    )


def concat_tables(kind: TableKind, tables: list[BoxTable]) -> BoxTable:
    """Concatenates tables of one kind (rows in order).

    Args:
        kind: the tables' kind (for the empty case).
        tables: the parts.

    Returns:
        One table.
    """
    tables = [t for t in tables if len(t)]
    if not tables:
        return BoxTable.empty(kind)
    if len(tables) == 1:
        return tables[0]
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(BoxTable):
        values = [getattr(t, f.name) for t in tables]
        if f.name == "extra":
            changes["extra"] = {}
        elif values[0] is None:
            changes[f.name] = None
        else:
            changes[f.name] = np.concatenate(values, axis=0)
    return BoxTable(**changes)


# ---------------------------------------------------------------------------------------------
# Runner


def track_segment(tracker: Tracker, segment: Segment) -> tuple[BoxTable, np.ndarray]:
    """Runs a tracker over one segment.

    Args:
        tracker: the tracker (reset here first).
        segment: the segment, F frames.

    Returns:
        All frames' tracks (TRACKS kind, rows in frame order) and (F,) per-frame wall times of
        ``step`` alone, in milliseconds.
    """
    tracker.reset()
    outputs: list[BoxTable] = []
    step_ms = np.zeros(len(segment), np.float64)
    for i, frame in enumerate(segment.frames()):
        t0 = time.perf_counter()
        out = tracker.step(frame)
        step_ms[i] = (time.perf_counter() - t0) * 1e3
        outputs.append(out)
    return concat_tables(TableKind.TRACKS, outputs), step_ms


@dataclasses.dataclass(frozen=True)
class _Job:
    data_dir: Path
    out_dir: Path
    segment: str
    tracker_name: str
    config_path: Path | None
    checkpoint: Path | None


_WORKER_TRACKERS: dict[tuple[Any, ...], Tracker] = {}


def _file_key(path: Path | None) -> tuple[Any, ...]:
    if path is None:
        return (None,)
    try:
        st = path.stat()
        return (str(path), st.st_mtime_ns, st.st_size)
    except OSError:
        return (str(path),)


def _run_job(job: _Job) -> np.ndarray:
    # One tracker per process and setting (model loading is not free); a file that changed
    # on disk is a new setting.
    key = (job.tracker_name, *_file_key(job.config_path), *_file_key(job.checkpoint))
    tracker = _WORKER_TRACKERS.get(key)
    if tracker is None:
        tracker = build_tracker(job.tracker_name, job.config_path, job.checkpoint)
        _WORKER_TRACKERS[key] = tracker
    segment = DatasetFolder(job.data_dir).read_segment(job.segment, labels=False)
    tracks, step_ms = track_segment(tracker, segment)
    write_table(job.out_dir / f"{job.segment}.parquet", TableKind.TRACKS, job.segment, tracks)
    return step_ms


def track_folder(
    data_dir: Path,
    out_dir: Path,
    tracker_name: str,
    *,
    config_path: Path | None = None,
    checkpoint: Path | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Tracks every segment of a dataset folder, writing ``OUT/<segment>.parquet`` atomically.

    Args:
        data_dir: dataset folder (DESIGN §3).
        out_dir: tracks folder to write into (created if absent).
        tracker_name: registered tracker name.
        config_path: tracker config TOML (default: shipped).
        checkpoint: checkpoint for learned trackers (default: shipped).
        workers: segments tracked in parallel processes.
        progress: show a progress bar on stderr.

    Returns:
        ``{"frames": int, "step_ms_p50": float, "step_ms_p99": float}`` over all frames.
    """
    from tqdm import tqdm

    from sttrack.commands._common import parallel_map

    data_dir, out_dir = Path(data_dir), Path(out_dir)
    names = DatasetFolder(data_dir).segment_names()
    # Build once here so that a bad name / config fails before any work (and before workers).
    build_tracker(tracker_name, config_path, checkpoint)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [_Job(data_dir, out_dir, n, tracker_name, config_path, checkpoint) for n in names]
    times: list[np.ndarray] = []
    bar = tqdm(total=len(jobs), desc=f"track {tracker_name}", unit="seg", disable=not progress)
    for step_ms in parallel_map(_run_job, jobs, workers):
        times.append(step_ms)
        bar.update(1)
    bar.close()
    all_ms = np.concatenate(times) if times else np.zeros(0)
    return {
        "frames": int(len(all_ms)),
        "step_ms_p50": float(np.percentile(all_ms, 50)) if len(all_ms) else 0.0,
        "step_ms_p99": float(np.percentile(all_ms, 99)) if len(all_ms) else 0.0,
    }
