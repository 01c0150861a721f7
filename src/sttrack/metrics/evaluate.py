"""Evaluate tracks against labels: the library entry points behind ``sttrack eval``.

Two passes, both per segment and therefore parallel and shardable:

1. CLEAR-MOT counts at every score cutoff (:func:`~sttrack.metrics.clear.clear_counts`), summed
   over segments; they fix each class's best MOTA cutoff.
2. IDF1 and HOTA counts at that cutoff (:func:`~sttrack.metrics.identity.identity_counts`).

An :class:`EvalResult` holds only integer sums, so results of disjoint segment sets merge exactly
(:meth:`EvalResult.merge`). To shard across machines: run pass 1 on every shard
(``evaluate(..., identity=False)``), merge, read :meth:`EvalResult.best_cutoffs`, run pass 2 on
every shard with ``identity_cutoffs=`` those, merge again.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from sttrack.commands._common import parallel_map
from sttrack.data.io import BoxTable, DatasetFolder, read_poses, read_table
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.metrics.clear import MOTA, best_cutoff_index, clear_counts, float32_cutoffs, summarize
from sttrack.metrics.config import CLASS_KEYS, EvalConfig
from sttrack.metrics.identity import hota_from_counts, identity_counts, idf1_from_counts
from sttrack.metrics.matching import NUM_FIELDS
from sttrack.metrics.sequence import (
    ClassSequence,
    build_sequences,
    duplicate_count,
    first_per_frame,
    id_codes,
)
from sttrack.types import TRACKED_TYPES


class EvalWarning(UserWarning):
    """A problem that does not stop the evaluation (e.g. a labelled segment without tracks)."""


@dataclasses.dataclass(frozen=True, eq=False)
class EvalResult:
    """Summed evaluation counts; every metric is derived from them.

    Attributes:
        level: evaluated difficulty level.
        config: the thresholds.
        clear: (C, S, 2, K, NUM_FIELDS) int64 CLEAR-MOT counts: class (vehicle, pedestrian,
            cyclist), subset (all, then each range bin), metric (MOTA, S-MOTA), cutoff.
        identity_cutoffs: per class, the cutoff at which ``identity`` and ``hota`` were counted
            (``None``: not computed).
        identity: (C, 3) int64 IDTP, IDFN, IDFP.
        hota: (C, A, 4) int64 HOTA counts per α.
        num_segments: how many segments were summed.
    """

    level: int
    config: EvalConfig
    clear: np.ndarray
    identity_cutoffs: tuple[float, ...] | None
    identity: np.ndarray
    hota: np.ndarray
    num_segments: int

    @classmethod
    def zeros(cls, level: int, config: EvalConfig,
              identity_cutoffs: tuple[float, ...] | None = None) -> EvalResult:
        """An empty result (the neutral element of :meth:`merge`)."""
        shape = (len(TRACKED_TYPES), len(config.range_bins_m) + 1, 2, len(config.score_cutoffs),
                 NUM_FIELDS)
        return cls(level, config, np.zeros(shape, np.int64), identity_cutoffs,
                   np.zeros((len(TRACKED_TYPES), 3), np.int64),
                   np.zeros((len(TRACKED_TYPES), len(config.hota_alphas), 4), np.int64), 0)

    def merge(self, other: EvalResult) -> EvalResult:
        """The result of the union of two disjoint sets of segments (exact).

        Raises:
            ValueError: if the levels, configs or identity cutoffs differ.
        """
        if self.level != other.level or self.config != other.config:
            raise ValueError("cannot merge results of different levels or configs")
        if self.identity_cutoffs != other.identity_cutoffs:
            raise ValueError("cannot merge identity counts taken at different cutoffs")
        return EvalResult(self.level, self.config, self.clear + other.clear,
                          self.identity_cutoffs, self.identity + other.identity,
                          self.hota + other.hota, self.num_segments + other.num_segments)

    def best_cutoffs(self) -> tuple[float, ...]:
        """Per class, the score cutoff of the highest MOTA (all ranges)."""
        return tuple(float(self.config.score_cutoffs[best_cutoff_index(self.clear[c, 0, MOTA])])
                     for c in range(len(TRACKED_TYPES)))

    def mota_curves(self, subset: int = 0) -> dict[str, np.ndarray]:
        """Per class, (K,) MOTA and S-MOTA at every cutoff: ``{"vehicle": (2, K) array}``."""
        from sttrack.metrics.clear import mota_curve

        return {key: np.stack([mota_curve(self.clear[c, subset, m]) for m in range(2)])
                for c, key in enumerate(CLASS_KEYS)}

    def class_metrics(self, subset: int = 0) -> dict[str, dict[str, Any]]:
        """Metrics per class with gt, for one subset (0: all ranges; 1..: range bins)."""
        out: dict[str, dict[str, Any]] = {}
        ident_ok = (subset == 0 and self.identity_cutoffs is not None
                    and self.identity_cutoffs == self.best_cutoffs())
        for c, key in enumerate(CLASS_KEYS):
            summary = summarize(self.clear[c, subset], self.config.score_cutoffs)
            if summary is None:
                continue
            motp_s = summary.pop("motp_s")
            if subset == 0:
                summary["idf1"] = idf1_from_counts(self.identity[c]) if ident_ok else None
                summary["hota"] = hota_from_counts(self.hota[c])["hota"] if ident_ok else None
            summary["motp_s"] = motp_s
            out[key] = summary
        return out

    def to_json(self) -> dict[str, Any]:
        """DESIGN §4's dict: ``{"level": L, "classes": {class: metrics}}`` (fractions)."""
        return {"level": self.level, "classes": self.class_metrics(0)}

    def range_bins(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Per range bin name (``"0-30"``...), the metrics of each class with gt in it."""
        return {name: self.class_metrics(b + 1)
                for b, name in enumerate(self.config.range_bin_names())}

    def hota_details(self) -> dict[str, dict[str, float]]:
        """Per class, HOTA with its DetA and AssA (at the identity cutoff)."""
        return {key: hota_from_counts(self.hota[c]) for c, key in enumerate(CLASS_KEYS)
                if self.clear[c, 0, MOTA, :, 0].max() > 0}


# ---------------------------------------------------------------------------------------------
# Per segment


def _sequences_nbytes(seqs: dict[Any, ClassSequence]) -> int:
    return sum(v.nbytes for seq in seqs.values() for v in vars(seq).values()
               if isinstance(v, np.ndarray))


def _segment_result(seqs: dict[Any, ClassSequence], level: int, config: EvalConfig,
                    identity_cutoffs: tuple[float, ...] | None, clear: bool = True) -> EvalResult:
    """Counts of one prepared segment: CLEAR (if ``clear``) and identity (if cutoffs given)."""
    result = EvalResult.zeros(level, config, identity_cutoffs)
    cutoffs = float32_cutoffs(config.score_cutoffs)
    alphas = np.asarray(config.hota_alphas, np.float64)
    for c, object_type in enumerate(TRACKED_TYPES):
        seq = seqs[object_type]
        if clear:
            result.clear[c] = clear_counts(seq, cutoffs, len(config.range_bins_m))
        if identity_cutoffs is not None:
            result.identity[c], result.hota[c] = identity_counts(seq, identity_cutoffs[c], alphas)
    return dataclasses.replace(result, num_segments=1)


CACHE_BYTES = 512 * 2**20
"""Prepared segments are kept between the two passes of :func:`evaluate_folder` up to this size."""


class _SequenceCache:
    """Prepared segments kept between the two passes of an evaluation (bounded)."""

    def __init__(self, max_bytes: int | None = None) -> None:
        self.max_bytes = CACHE_BYTES if max_bytes is None else max_bytes
        self.nbytes = 0
        self.items: dict[str, dict[Any, ClassSequence]] = {}

    def put(self, name: str, seqs: dict[Any, ClassSequence]) -> None:
        size = _sequences_nbytes(seqs)
        if self.nbytes + size <= self.max_bytes:
            self.nbytes += size
            self.items[name] = seqs

    def pop(self, name: str) -> dict[Any, ClassSequence] | None:
        seqs = self.items.pop(name, None)
        if seqs is not None:
            self.nbytes -= _sequences_nbytes(seqs)
        return seqs


def _check_in_memory(table: BoxTable, where: str, is_labels: bool) -> None:
    """The file readers' value rules, for tables handed over in memory."""
    from sttrack.types import BOX_COLUMNS

    bad = ~np.isfinite(table.boxes)
    if bad.any():
        r, c = (int(x) for x in np.argwhere(bad)[0])
        raise InputError(f"non-finite value {table.boxes[r, c]}", path=where,
                         column=BOX_COLUMNS[c], row=r)
    if table.scores is not None:
        bad_s = ~((table.scores >= 0) & (table.scores <= 1))
        if bad_s.any():
            r = int(np.flatnonzero(bad_s)[0])
            raise InputError(f"score {table.scores[r]} outside [0, 1]", path=where,
                             column="score", row=r)
    if is_labels and table.object_ids is not None and len(table):
        codes = id_codes(table.object_ids)
        ts = table.timestamps_micros
        dup = ~first_per_frame(ts, codes, table.types)
        if dup.any():
            r = int(np.flatnonzero(dup)[0])
            raise InputError(f"duplicate object_id {table.object_ids[r]!r} within type "
                             f"{int(table.types[r])} and frame {ts[r]}", path=where,
                             column="object_id", row=r)


def _frames_of(labels: BoxTable, tracks: BoxTable) -> np.ndarray:
    return np.union1d(labels.timestamps_micros, tracks.timestamps_micros).astype(np.int64)


def _warn_missing(names: list[str], where: str) -> None:
    if names:
        shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
        warnings.warn(f"{len(names)} labelled segment(s) have no tracks in {where} "
                      f"(all their objects count as misses): {shown}", EvalWarning, stacklevel=3)


def _warn_duplicates(counts: dict[str, int], where: str) -> None:
    """One warning for the tracks tables that repeat an id within a class and frame."""
    bad = {name: n for name, n in counts.items() if n}
    if bad:
        shown = ", ".join(f"{name}: {n}" for name, n in list(bad.items())[:5]) + (
            ", ..." if len(bad) > 5 else "")
        warnings.warn(f"{sum(bad.values())} track row(s) in {len(bad)} segment(s) of {where} "
                      "repeat an object_id within one class and frame (a malformed tracker; at "
                      "each score cutoff the first such row passing it is used, later ones are "
                      f"ignored): {shown}", EvalWarning, stacklevel=3)


def evaluate(labels: Mapping[str, BoxTable], tracks: Mapping[str, BoxTable], *, level: int = 2,
             config: EvalConfig | None = None, identity: bool = True,
             identity_cutoffs: tuple[float, ...] | None = None) -> EvalResult:
    """Evaluates in-memory tracks against labels (DESIGN §5).

    Args:
        labels: per segment, its labels table (boxes in the vehicle frame of each timestamp).
        tracks: per segment, its tracks table (same frames). A labelled segment without tracks
            is evaluated with no predictions (one :class:`EvalWarning`); track rows repeating
            an id within one class and frame are counted in one :class:`EvalWarning` (at each
            cutoff the first row passing it is used, DESIGN §5).
        level: difficulty level, 1 or 2.
        config: thresholds (default :class:`EvalConfig`).
        identity: also count IDF1 and HOTA (at the best MOTA cutoffs, or ``identity_cutoffs``).
        identity_cutoffs: per class, the cutoffs for IDF1/HOTA (for sharded evaluation).

    Returns:
        The summed counts.

    Raises:
        InputError: tracks for a segment that has no labels; a bad level.
    """
    config = config or EvalConfig()
    if level not in (1, 2):
        raise InputError(f"level must be 1 or 2, got {level}")
    extra = sorted(set(tracks) - set(labels))
    if extra:
        raise InputError(f"tracks for segment {extra[0]!r}, which has no labels",
                         path=f"tracks[{extra[0]!r}]", column="segment", row=0)
    names = sorted(labels)
    for n in names:
        _check_in_memory(labels[n], f"labels[{n!r}]", is_labels=True)
        if n in tracks:
            _check_in_memory(tracks[n], f"tracks[{n!r}]", is_labels=False)
    _warn_missing([n for n in names if n not in tracks], "the tracks mapping")
    _warn_duplicates({n: duplicate_count(tracks[n]) for n in names if n in tracks},
                     "the tracks mapping")
    empty = BoxTable.empty(TableKind.TRACKS)
    cache = _SequenceCache()

    def prepared(name: str) -> dict[Any, ClassSequence]:
        seqs = cache.pop(name)
        if seqs is None:
            lab, trk = labels[name], tracks.get(name, empty)
            seqs = build_sequences(lab, trk, _frames_of(lab, trk), level=level, config=config)
        return seqs

    if identity_cutoffs is not None:
        result = EvalResult.zeros(level, config, identity_cutoffs)
        for n in names:
            result = result.merge(_segment_result(prepared(n), level, config, identity_cutoffs))
        return result
    first = EvalResult.zeros(level, config)
    for n in names:
        seqs = prepared(n)
        first = first.merge(_segment_result(seqs, level, config, None))
        if identity:
            cache.put(n, seqs)
    if not identity:
        return first
    cutoffs = first.best_cutoffs()
    second = EvalResult.zeros(level, config, cutoffs)
    for n in names:
        second = second.merge(_segment_result(prepared(n), level, config, cutoffs, clear=False))
    return dataclasses.replace(second, clear=first.clear)


# ---------------------------------------------------------------------------------------------
# Folders


def _check_track_frames(tracks: BoxTable, frames: np.ndarray, path: Path) -> None:
    bad = ~np.isin(tracks.timestamps_micros, frames)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise InputError(f"timestamp {tracks.timestamps_micros[r]} is not a frame of the "
                         "segment's poses table", path=path, column="timestamp_micros", row=r)


def _load_sequences(name: str, data_dir: str, tracks_dir: str, level: int, config: EvalConfig
                    ) -> tuple[dict[Any, ClassSequence], int]:
    """The prepared segment, and how many of its track rows repeat an id (class and frame)."""
    folder = DatasetFolder(data_dir)
    _, frames, _ = read_poses(folder.path(TableKind.POSES, name), name)
    labels_path = folder.path(TableKind.LABELS, name)
    labels = read_table(labels_path, TableKind.LABELS, name)
    bad = ~np.isin(labels.timestamps_micros, frames)
    if bad.any():
        raise InputError("timestamp is not a frame of the segment's poses table", path=labels_path,
                         column="timestamp_micros", row=int(np.flatnonzero(bad)[0]))
    tracks_path = Path(tracks_dir) / f"{name}.parquet"
    if tracks_path.exists():
        tracks = read_table(tracks_path, TableKind.TRACKS, name)
        _check_track_frames(tracks, frames, tracks_path)
    else:
        tracks = BoxTable.empty(TableKind.TRACKS)
    codes = id_codes(tracks.object_ids) if tracks.object_ids is not None else None
    seqs = build_sequences(labels, tracks, frames, level=level, config=config, track_codes=codes)
    return seqs, duplicate_count(tracks, codes)


def _phase1(name: str, *, data_dir: str, tracks_dir: str, level: int, config: EvalConfig
            ) -> tuple[str, EvalResult, dict[Any, ClassSequence], int]:
    """CLEAR counts of one segment, its sequences for the identity pass, its duplicate rows."""
    seqs, n_duplicates = _load_sequences(name, data_dir, tracks_dir, level, config)
    return name, _segment_result(seqs, level, config, None), seqs, n_duplicates


def _phase2(name: str, *, data_dir: str, tracks_dir: str, level: int, config: EvalConfig,
            identity_cutoffs: tuple[float, ...]) -> EvalResult:
    """Identity counts of one segment at the given cutoffs (re-reading it)."""
    seqs, _ = _load_sequences(name, data_dir, tracks_dir, level, config)
    return _segment_result(seqs, level, config, identity_cutoffs, clear=False)


class _NoBar:
    """Stands in for a disabled tqdm bar, so that ``--no-progress`` does not import tqdm."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, n: int = 1) -> None:
        """Does nothing."""


def _progress_bar(total: int, desc: str, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="seg")


def evaluate_folder(data_dir: str | Path, tracks_dir: str | Path, *, level: int = 2,
                    workers: int = 1, progress: bool = True, config: EvalConfig | None = None,
                    segments: list[str] | None = None) -> EvalResult:
    """Evaluates a tracks folder against a dataset folder's labels.

    Args:
        data_dir: dataset folder (``labels/`` and ``poses/`` are read).
        tracks_dir: tracks folder, ``<segment>.parquet`` per segment.
        level: difficulty level, 1 or 2.
        workers: processes (segments are evaluated in parallel).
        progress: show progress bars on stderr.
        config: thresholds.
        segments: evaluate only these labelled segments (default: all).

    Returns:
        The result over all labelled segments.

    Raises:
        InputError: no labels; tracks for a segment absent from the labels; malformed files
            (naming file, column and row).
    """
    config = config or EvalConfig()
    if level not in (1, 2):
        raise InputError(f"level must be 1 or 2, got {level}")
    folder = DatasetFolder(data_dir)
    poses_names = set(folder.segment_names())
    labels_dir = folder.root / TableKind.LABELS.value
    if not labels_dir.is_dir():
        raise InputError("dataset folder has no labels/ sub-folder: nothing to evaluate against",
                         path=folder.root)
    labelled = sorted(p.stem for p in labels_dir.glob("*.parquet") if not p.name.startswith("."))
    labelled = [n for n in labelled if n in poses_names]
    if not labelled:
        raise InputError("no labelled segments (labels/ holds no segment of poses/)",
                         path=labels_dir)
    tracks_root = Path(tracks_dir)
    if not tracks_root.is_dir():
        raise InputError("tracks folder not found", path=tracks_root)
    track_names = sorted(p.stem for p in tracks_root.glob("*.parquet")
                         if not p.name.startswith("."))
    if not track_names:
        raise InputError("tracks folder holds no <segment>.parquet file (is it a tracks folder?)",
                         path=tracks_root)
    extra = sorted(set(track_names) - set(labelled))
    if extra:
        raise InputError(f"tracks for segment {extra[0]!r}, which has no labels in {labels_dir}",
                         path=tracks_root / f"{extra[0]}.parquet", column="segment", row=0)
    names = labelled if segments is None else [n for n in labelled if n in set(segments)]
    _warn_missing([n for n in names if n not in set(track_names)], str(tracks_root))
    common: dict[str, Any] = {"data_dir": str(data_dir), "tracks_dir": str(tracks_root),
                              "level": level, "config": config}
    # The prepared segments of pass 1 come back to this process and are kept (up to a memory
    # bound) for pass 2, which is cheap; segments beyond the bound are read again.
    cache = _SequenceCache()
    first = EvalResult.zeros(level, config)
    duplicates: dict[str, int] = {}
    with _progress_bar(len(names), "eval: MOTA sweep", progress) as bar:
        for name, result, seqs, n_duplicates in parallel_map(partial(_phase1, **common), names,
                                                             workers):
            first = first.merge(result)
            cache.put(name, seqs)
            duplicates[name] = n_duplicates
            bar.update(1)
    _warn_duplicates(duplicates, str(tracks_root))
    cutoffs = first.best_cutoffs()
    second = EvalResult.zeros(level, config, cutoffs)
    with _progress_bar(len(names), "eval: IDF1/HOTA", progress) as bar:
        again: list[str] = []
        for name in names:
            kept = cache.pop(name)
            if kept is None:
                again.append(name)
                continue
            second = second.merge(_segment_result(kept, level, config, cutoffs, clear=False))
            bar.update(1)
        for result in parallel_map(partial(_phase2, identity_cutoffs=cutoffs, **common), again,
                                   workers):
            second = second.merge(result)
            bar.update(1)
    return dataclasses.replace(second, clear=first.clear)
