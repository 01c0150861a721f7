"""Whole-dataset conversions: WOD files -> a dataset folder, and a tracks folder -> v1 Objects.

``import_waymo`` builds a dataset folder (DESIGN §3) from a WOD v2 folder (labels from
``lidar_box``, poses from ``vehicle_pose``) and/or a v1 ``Objects`` prediction file (detections).
Frames are the poses' timestamps: every label and detection must fall on one. The folder is
written under a temporary name next to ``out`` and renamed at the end, so a failed import leaves
nothing behind and a reader never sees a half-imported dataset.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sttrack.data.io import BoxTable, DatasetFolder, Segment, read_tracks_folder, umask_mode
from sttrack.data.schema import TableKind
from sttrack.data.waymo import v1, v2
from sttrack.errors import InputError


@dataclasses.dataclass(frozen=True)
class ImportSummary:
    """What an import wrote.

    Attributes:
        segments: number of segments.
        frames: number of frames over all segments.
        labels: number of ground-truth boxes (0 without ``lidar_box``).
        detections: number of detections (0 without a detections file).
        has_labels: whether a ``labels/`` folder was written.
    """

    segments: int
    frames: int
    labels: int
    detections: int
    has_labels: bool


class IdentityPosesWarning(UserWarning):
    """Detections were imported with identity ego poses (no ``vehicle_pose`` given)."""


def _check_detection_frames(detections: dict[str, BoxTable], rows: dict[str, np.ndarray],
                            frames: dict[str, np.ndarray], path: Path) -> None:
    """Every detection's segment and timestamp must be a frame of the poses (names the object)."""
    for name, table in detections.items():
        if name not in frames:
            raise InputError(f"context_name {name!r} has no vehicle_pose in the WOD v2 folder "
                             "(wrong --wod-v2 folder, or a prediction file for another split?)",
                             path=path, column="context_name", row=int(rows[name].min()))
        bad = ~np.isin(table.timestamps_micros, frames[name])
        if bad.any():
            r = int(rows[name][bad].min())
            raise InputError(f"frame_timestamp_micros {table.timestamps_micros[rows[name] == r][0]}"
                             f" of segment {name!r} is not a frame of its vehicle_pose", path=path,
                             column="frame_timestamp_micros", row=r)


def import_waymo(
    out: str | Path,
    wod_v2: str | Path | None = None,
    detections: str | Path | None = None,
    identity_poses: bool = False,
    progress: bool | None = None,
) -> ImportSummary:
    """Imports Waymo Open Dataset files into a new dataset folder.

    Args:
        out: the dataset folder to create; absent or empty.
        wod_v2: a WOD v2 folder with ``vehicle_pose/`` and, for labelled data, ``lidar_box/``.
        detections: a v1 ``Objects`` binary of detections (``context_name`` = segment).
        identity_poses: without ``wod_v2``, give every segment identity ego poses at the unique
            timestamps of its detections (correct only for a stationary ego; tracks then live
            in the vehicle frame). Warns with :class:`IdentityPosesWarning`.
        progress: show a progress bar on stderr (None: when stderr is a terminal).

    Returns:
        What was written. Segments without detections get an empty detections table; without
        ``lidar_box/`` no ``labels/`` folder is written (unlabelled data).

    Raises:
        InputError: bad arguments or bad input files (naming file, column, row), or ``out``
            not absent or empty.
    """
    if wod_v2 is None and detections is None:
        raise InputError("nothing to import: give --wod-v2 DIR and/or --detections FILE.bin")
    if wod_v2 is None and not identity_poses:
        raise InputError("detections need ego poses to be tracked: also give --wod-v2 DIR "
                         "(with its vehicle_pose/ component), or --identity-poses to assume a "
                         "stationary ego", path=detections)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("output exists and is not an empty folder; choose a new one or remove it",
                         path=out)
    det_path = None if detections is None else Path(detections)
    dets, det_rows = ({}, {}) if det_path is None else v1.read_objects(det_path, return_rows=True)

    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    box_files: dict[str, list[Path]] = {}
    has_labels = False
    if wod_v2 is not None:
        root = Path(wod_v2)
        if not root.is_dir():
            raise InputError("WOD v2 folder not found", path=root)
        if not (root / "vehicle_pose").is_dir():
            raise InputError("no vehicle_pose/ component (the ego poses define the frames)",
                             path=root)
        pose_files = v2.segment_files(root / "vehicle_pose", v2.VEHICLE_POSE_COLUMNS)
        poses = {n: v2.read_vehicle_pose(files, n) for n, files in pose_files.items()}
        has_labels = (root / "lidar_box").is_dir()
        if has_labels:
            box_files = v2.segment_files(root / "lidar_box", v2.LIDAR_BOX_COLUMNS)
            extra = sorted(set(box_files) - set(pose_files))
            if extra:
                raise InputError(f"segment {extra[0]!r} has boxes but no vehicle_pose",
                                 path=box_files[extra[0]][0], column=v2.SEGMENT)
        if det_path is not None:
            _check_detection_frames(dets, det_rows, {n: p[0] for n, p in poses.items()}, det_path)
    else:
        warnings.warn("no ego poses given: using identity poses (--identity-poses); correct only "
                      "for a stationary ego", IdentityPosesWarning, stacklevel=2)
        for name, table in dets.items():
            ts = np.unique(table.timestamps_micros)
            poses[name] = (ts, np.broadcast_to(np.eye(4), (len(ts), 4, 4)).copy())
    names = sorted(poses)
    if not names:
        raise InputError("no segments to import (the detections file holds no Object)",
                         path=det_path)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    os.chmod(tmp, umask_mode(directory=True))
    folder = DatasetFolder(tmp)
    frames = labels = detected = 0
    try:
        bar = tqdm(names, desc="import-waymo", unit="segment", file=sys.stderr,
                   disable=(not sys.stderr.isatty()) if progress is None else not progress)
        for name in bar:
            ts, world_from_vehicle = poses[name]
            lab = None
            if has_labels:
                lab = (v2.read_lidar_box(box_files[name], name, ts) if name in box_files
                       else BoxTable.empty(TableKind.LABELS))
                labels += len(lab)
            det = dets.get(name, BoxTable.empty(TableKind.DETECTIONS))
            detected += len(det)
            frames += len(ts)
            folder.write_segment(Segment(name, ts, world_from_vehicle, det, lab))
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ImportSummary(segments=len(names), frames=frames, labels=labels, detections=detected,
                         has_labels=has_labels)


def export_waymo(tracks: str | Path, out: str | Path, progress: bool | None = None) -> int:
    """Writes every segment of a tracks folder as one v1 ``Objects`` binary, atomically.

    Args:
        tracks: a tracks folder (``<segment>.parquet`` files).
        out: the ``.bin`` file (replaced if it exists).
        progress: show a progress bar on stderr (None: when stderr is a terminal).

    Returns:
        The number of objects written.
    """
    tracks = Path(tracks)
    tables = read_tracks_folder(tracks)
    if not tables:
        raise InputError("no tracks (the folder holds no .parquet file)", path=tracks)
    bar = tqdm(sorted(tables.items()), desc="export-waymo", unit="segment", file=sys.stderr,
               disable=(not sys.stderr.isatty()) if progress is None else not progress)
    return v1.write_objects(out, bar)
