"""Replays of the segments of a dataset folder: validation first, then one atomic file each.

Everything that can be wrong with the input (a tracks folder holding segments the dataset lacks,
an unknown segment, a frame range that is empty for a segment, malformed tables) is found before
the first file is written; each file is written under a temporary name and renamed.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sttrack.commands._common import fresh_output_dir
from sttrack.data.io import BoxTable, DatasetFolder, read_poses, read_table, write_text_atomic
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.metrics.config import EvalConfig
from sttrack.view.html import render_html
from sttrack.view.mcap_writer import write_mcap
from sttrack.view.scene import build_scene, frame_slice

FORMATS = ("html", "mcap")


def _tracks_segments(root: Path, dataset_segments: Sequence[str], data_root: Path) -> list[str]:
    if not root.is_dir():
        raise InputError("tracks folder not found", path=root)
    names = sorted(p.stem for p in root.glob("*.parquet") if not p.name.startswith("."))
    if not names:
        raise InputError("tracks folder holds no <segment>.parquet file (is it a tracks folder?)",
                         path=root)
    extra = [n for n in names if n not in set(dataset_segments)]
    if extra:
        more = f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""
        raise InputError(f"tracks for segment {extra[0]!r}{more}, which the dataset folder "
                         f"{data_root} lacks", path=root / f"{extra[0]}.parquet",
                         column="segment", row=0)
    return names


def _read_tracks(root: Path, segment: str, frames_micros: np.ndarray) -> BoxTable:
    path = root / f"{segment}.parquet"
    if not path.exists():
        return BoxTable.empty(TableKind.TRACKS)
    table = read_table(path, TableKind.TRACKS, segment)
    bad = ~np.isin(table.timestamps_micros, frames_micros)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise InputError(f"timestamp {table.timestamps_micros[r]} is not a frame of the segment's "
                         "poses table", path=path, column="timestamp_micros", row=r)
    return table


def best_cutoffs(data_dir: str | Path, tracks: Mapping[str, str | Path], *, level: int = 2,
                 workers: int = 1, config: EvalConfig | None = None
                 ) -> dict[str, dict[str, float]]:
    """Per tracker, per class key, MOTA's best score cutoff over its whole tracks folder.

    These are the cutoffs ``sttrack eval --data DIR --tracks TRACKS`` reports.
    """
    from sttrack.metrics import EvalWarning, evaluate_folder
    from sttrack.metrics.config import CLASS_KEYS

    out = {}
    for name, root in tracks.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EvalWarning)
            result = evaluate_folder(data_dir, root, level=level, workers=workers,
                                     progress=False, config=config)
        out[name] = dict(zip(CLASS_KEYS, result.best_cutoffs(), strict=True))
    return out


def write_views(data_dir: str | Path, tracks: Mapping[str, str | Path], out: str | Path, *,
                segments: Sequence[str] | None = None,
                frames: tuple[int | None, int | None] = (None, None),
                formats: Sequence[str] = FORMATS, level: int = 2, workers: int = 1,
                cutoffs: Mapping[str, Mapping[str, float]] | None = None,
                config: EvalConfig | None = None, progress: bool = False) -> list[Path]:
    """Writes ``OUT/<segment>.html`` and ``OUT/<segment>.mcap`` for segments of a dataset folder.

    Args:
        data_dir: the dataset folder.
        tracks: per tracker name (shown in the replay), its tracks folder.
        out: output folder, absent or empty (created).
        segments: the segments to replay (default: every segment of the dataset folder).
        frames: ``(start, stop)`` frame indices, Python slice semantics, for every segment.
        formats: which of ``"html"``, ``"mcap"`` to write.
        level: difficulty level of the events.
        workers: processes for the evaluation that finds each tracker's best cutoffs.
        cutoffs: per tracker, per class key, the score cutoffs of the events (default: MOTA's best
            over each whole tracks folder, as ``sttrack eval`` reports them).
        config: evaluation thresholds.
        progress: a progress bar over the segments on stderr.

    Returns:
        The written files, in segment order.

    Raises:
        InputError: before anything is written, for a tracks folder with segments the dataset
            lacks, an unknown segment, a frame range empty for a segment or a non-empty output
            folder; for a malformed table, before that segment's files.
    """
    folder = DatasetFolder(data_dir)
    names = folder.segment_names()
    unknown_formats = [f for f in formats if f not in FORMATS]
    if unknown_formats or not formats:
        raise InputError(f"unknown format(s) {', '.join(unknown_formats) or '(none)'}; known: "
                         f"{', '.join(FORMATS)}", path="--format")
    roots = {name: Path(root) for name, root in tracks.items()}
    for root in roots.values():
        _tracks_segments(root, names, folder.root)
    chosen = list(segments) if segments else names
    for s in chosen:
        if s not in names:
            shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
            raise InputError(f"segment {s!r} is not in the dataset folder {folder.root} "
                             f"(it has {len(names)}: {shown})", path="--segment")
    frame_ts = {}
    for s in chosen:
        _, ts, _ = read_poses(folder.path(TableKind.POSES, s), s)
        frame_slice(len(ts), frames, s)
        frame_ts[s] = ts
    if cutoffs is None and folder.has_labels and roots:
        cutoffs = best_cutoffs(folder.root, roots, level=level, workers=workers, config=config)
    out = fresh_output_dir(out)  # absent or empty: old and new replays are never mixed
    written = []
    # One segment at a time (thousands may be asked for); a malformed table stops the run
    # before that segment's files, the earlier ones being complete.
    for s in tqdm(chosen, desc="view", unit="seg", disable=not progress):
        segment = folder.read_segment(s)
        tables = {n: _read_tracks(r, s, frame_ts[s]) for n, r in roots.items()}
        scene = build_scene(segment, tables, frames=frames, cutoffs=cutoffs, level=level,
                            config=config)
        if "html" in formats:
            path = out / f"{segment.name}.html"
            write_text_atomic(path, render_html(scene))
            written.append(path)
        if "mcap" in formats:
            path = out / f"{segment.name}.mcap"
            write_mcap(scene, path)
            written.append(path)
    return written
