"""Report figures: a BEV scene, gt vs estimated state over time, and MOTP_velocity by speed bin.

Figures are drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas (no pyplot global
state, no display needed), saved as PNG without a timestamp and written atomically, so the same
inputs give the same bytes.

The state-over-time plot associates tracks to ground truth per frame with a simple gated nearest
match (Hungarian on BEV centre distance, same type, distance below a per-class gate); this is for
picking and plotting objects only, not an evaluation (the metrics live in :mod:`sttrack.metrics`).
Null track speeds or accelerations count as 0, as in the evaluation (DESIGN §5).
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # a no-op unless pyplot was imported with another backend

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from scipy.optimize import linear_sum_assignment

from sttrack.data.io import BoxTable, Segment, atomic_open
from sttrack.errors import InputError
from sttrack.geometry.transforms import inverse_pose, transform_points
from sttrack.report.tables import CLASS_TITLES, SPEED_BINS, metric_value, present_classes
from sttrack.types import ObjectType

EGO_LENGTH_M, EGO_WIDTH_M = 4.8, 2.1
"""Outline drawn for the ego vehicle (a typical WOD vehicle; the dataset does not store it)."""

GATE_M: dict[int, float] = {ObjectType.VEHICLE: 2.0, ObjectType.PEDESTRIAN: 1.0,
                            ObjectType.CYCLIST: 1.5}
"""Centre-distance gate of the plotting association, per type (m)."""

TRACKER_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
# tab20 without its greys (taken by the ground truth), reordered so that neighbouring indices
# are distinct hues (dark shades, then light).
_ID_COLORS = [matplotlib.colormaps["tab20"](i)
              for i in (*range(0, 20, 2), *range(1, 20, 2)) if i not in (14, 15)]


def _save(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Renders a figure to PNG bytes and writes them atomically (temporary name, rename)."""
    path = Path(path)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    with atomic_open(path, "wb") as f:
        f.write(buf.getvalue())
    return path


def id_color(object_id: str) -> tuple[float, float, float, float]:
    """A stable colour per track id (the same id has the same colour in every figure and run)."""
    return tuple(_ID_COLORS[zlib.crc32(str(object_id).encode()) % len(_ID_COLORS)])  # type: ignore[return-value]


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """BEV corners of boxes.

    Args:
        boxes: (N, 7) x, y, z, length, width, height, heading.

    Returns:
        (N, 4, 2) corners, counter-clockwise from front-left.
    """
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float) * 0.5
    local = half[None] * boxes[:, None, [3, 4]]  # (N, 4, 2) along (heading, left)
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
    return np.einsum("nij,nkj->nki", rot, local) + boxes[:, None, :2]


def _frame_rows(table: BoxTable, ts: int) -> np.ndarray:
    lo, hi = np.searchsorted(table.timestamps_micros, [ts, ts + 1])
    return np.arange(lo, hi)


def _motion(values: np.ndarray) -> np.ndarray:
    """Null (NaN) motion counts as 0, as in the evaluation."""
    return np.nan_to_num(values, nan=0.0)


def _draw_boxes(ax: Any, boxes: np.ndarray, edge: Any, face: Any, lw: float, **kw: Any) -> None:
    corners = box_corners(boxes)
    for i, poly in enumerate(corners):
        e = edge[i] if isinstance(edge, list) else edge
        f = face[i] if isinstance(face, list) else face
        ax.add_patch(Polygon(poly, closed=True, edgecolor=e, facecolor=f, lw=lw, **kw))
        front = poly[[0, 3]].mean(axis=0)  # heading tick: centre -> front face
        ax.plot([boxes[i, 0], front[0]], [boxes[i, 1], front[1]], color=e, lw=lw, **kw)


def plot_bev_scene(segment: Segment, tracks: BoxTable, frame_index: int, path: str | Path, *,
                   tracker_name: str | None = None, tail_s: float = 2.0,
                   range_m: float | None = None, show_detections: bool = True) -> Path:
    """One frame in bird's-eye view, in the vehicle frame of that frame.

    Ground-truth boxes are grey outlines, tracks filled boxes coloured by id with their velocity
    as an arrow (length = 1 s of motion) and their recent trail, detections small crosses, and
    the ego an outline at the origin facing +x.

    Args:
        segment: the segment (labels optional).
        tracks: the tracker's output for the segment (tracks table).
        frame_index: 0-based frame of the segment.
        path: the PNG to write.
        tracker_name: shown in the title.
        tail_s: trail length of each track, seconds (0: none).
        range_m: half-width of the view (default: fitted to the boxes, 20..80 m).
        show_detections: draw the frame's detections.

    Returns:
        ``path``.
    """
    if not 0 <= frame_index < len(segment):
        raise InputError(f"frame {frame_index} out of range: segment {segment.name!r} has "
                         f"{len(segment)} frames")
    ts = int(segment.timestamps_micros[frame_index])
    vehicle_from_world = inverse_pose(segment.world_from_vehicle[frame_index])
    trk = tracks.take(_frame_rows(tracks, ts))
    gt = (segment.labels.take(_frame_rows(segment.labels, ts)) if segment.labels is not None
          else None)
    det = segment.detections.take(_frame_rows(segment.detections, ts))

    fig = Figure(figsize=(9.0, 9.0))
    ax = fig.add_subplot(1, 1, 1)
    handles: list[Any] = []
    if gt is not None and len(gt):
        _draw_boxes(ax, gt.boxes, "0.35", "none", 1.0, ls="--", zorder=2)
    handles.append(ax.plot([], [], color="0.35", ls="--", lw=1.0, label="ground truth")[0])
    if show_detections and len(det):
        handles.append(ax.scatter(det.boxes[:, 0], det.boxes[:, 1], marker="x", s=14, lw=0.8,
                                  color="0.55", zorder=3, label="detections"))
    if len(trk):
        assert trk.object_ids is not None
        colors = [id_color(i) for i in trk.object_ids]
        faces = [(*c[:3], 0.35) for c in colors]
        _draw_boxes(ax, trk.boxes, colors, faces, 1.4, zorder=4)
        v = _motion(trk.speed)
        ax.quiver(trk.boxes[:, 0], trk.boxes[:, 1], v[:, 0], v[:, 1], color=colors,
                  angles="xy", scale_units="xy", scale=1.0, width=0.004, zorder=5)
        if tail_s > 0:
            _draw_trails(ax, segment, tracks, frame_index, vehicle_from_world, tail_s)
        for i, oid in enumerate(trk.object_ids):
            ax.annotate(str(oid), (float(trk.boxes[i, 0]), float(trk.boxes[i, 1])),
                        xytext=(4, 4), textcoords="offset points", fontsize=7, color=colors[i],
                        zorder=6)
    handles.append(Polygon(np.zeros((3, 2)), facecolor=(0.12, 0.47, 0.71, 0.35),
                           edgecolor=(0.12, 0.47, 0.71), label="tracks (colour = id)"))
    handles.append(Line2D([], [], color="k", marker=r"$\rightarrow$", markersize=12, lw=0,
                          label="track velocity (arrow = 1 s of motion)"))
    ego = np.array([[0.0, 0.0, 0.0, EGO_LENGTH_M, EGO_WIDTH_M, 1.7, 0.0]])
    ax.add_patch(Polygon(box_corners(ego)[0], closed=True, facecolor="k", edgecolor="k",
                         zorder=6))
    handles.append(Polygon(np.zeros((3, 2)), facecolor="k", label="ego"))

    extent = range_m
    if extent is None:
        pts = [b.boxes[:, :2] for b in (trk, gt, det) if b is not None and len(b)]
        reach = np.abs(np.concatenate(pts)).max() if pts else 20.0
        extent = float(np.clip(np.ceil((reach + 5.0) / 10.0) * 10.0, 20.0, 80.0))
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.grid(True, color="0.9", lw=0.6)
    ax.set_xlabel("x, forward (m)")
    ax.set_ylabel("y, left (m)")
    who = f"{tracker_name} tracks" if tracker_name else "tracks"
    ax.set_title(f"{who} in BEV - segment {segment.name}, frame {frame_index} "
                 f"(t = {(ts - segment.timestamps_micros[0]) / 1e6:.1f} s)\n"
                 f"{len(trk)} tracks, {0 if gt is None else len(gt)} gt boxes, "
                 f"{len(det)} detections; vehicle frame", fontsize=10)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=5,
              fontsize=8, frameon=False)
    fig.tight_layout()
    return _save(fig, path, dpi=150)


def _draw_trails(ax: Any, segment: Segment, tracks: BoxTable, frame_index: int,
                 vehicle_from_world: np.ndarray, tail_s: float) -> None:
    """Trails of the tracks alive at ``frame_index``: their centres over the last ``tail_s``."""
    ts_now = segment.timestamps_micros[frame_index]
    first = int(np.searchsorted(segment.timestamps_micros, ts_now - tail_s * 1e6, side="left"))
    frame_of = {int(t): k for k, t in enumerate(segment.timestamps_micros)}
    window = (tracks.timestamps_micros >= segment.timestamps_micros[first]) & (
        tracks.timestamps_micros <= ts_now)
    past = tracks.take(np.flatnonzero(window))
    if not len(past):
        return
    assert past.object_ids is not None
    frames = np.array([frame_of.get(int(t), -1) for t in past.timestamps_micros])
    keep = frames >= 0
    past, frames = past.take(np.flatnonzero(keep)), frames[keep]
    # Each centre is in the vehicle frame of its own timestamp: go through the world frame.
    centers = np.column_stack([past.boxes[:, :2], np.zeros(len(past))])
    world = np.einsum("nij,nj->ni", segment.world_from_vehicle[frames][:, :3, :3], centers) + \
        segment.world_from_vehicle[frames][:, :3, 3]
    now = transform_points(vehicle_from_world, world)
    alive = set(tracks.object_ids[tracks.timestamps_micros == ts_now].tolist())  # type: ignore[index]
    for oid in sorted(alive):
        rows = np.flatnonzero(past.object_ids == oid)
        if len(rows) > 1:
            ax.plot(now[rows, 0], now[rows, 1], color=id_color(oid), lw=1.0, alpha=0.8, zorder=3)


def match_tracks_to_gt(labels: BoxTable, tracks: BoxTable) -> np.ndarray:
    """Gated nearest association of tracks to ground truth, per frame.

    Args:
        labels: (G rows) ground truth of a segment.
        tracks: (M rows) tracks of the same segment.

    Returns:
        (G,) int64: the row in ``tracks`` matched to each gt row, -1 where none.
    """
    match = np.full(len(labels), -1, np.int64)
    gates = np.array([GATE_M.get(int(t), 1.0) for t in labels.types])
    for ts in np.unique(labels.timestamps_micros):
        g = _frame_rows(labels, int(ts))
        t = _frame_rows(tracks, int(ts))
        if not len(g) or not len(t):
            continue
        dist = np.linalg.norm(labels.boxes[g, None, :2] - tracks.boxes[None, t, :2], axis=-1)
        ok = (labels.types[g, None] == tracks.types[None, t]) & (dist < gates[g, None])
        cost = np.where(ok, dist, 1e6)
        rows, cols = linear_sum_assignment(cost)
        good = ok[rows, cols]
        match[g[rows[good]]] = t[cols[good]]
    return match


def select_objects(segment: Segment, tracks_by_tracker: Mapping[str, BoxTable],
                   num_objects: int = 3, min_speed_mps: float = 1.0) -> list[str]:
    """Picks well-tracked moving gt objects to plot.

    Objects are ranked by the number of frames in which every tracker has a match (the worst
    tracker counts), then by their top speed; objects whose top speed is below
    ``min_speed_mps`` come last. Ties break by id, so the choice is deterministic. The best
    object of each class comes first, so that a few rows show vehicles and pedestrians.

    Returns:
        Up to ``num_objects`` gt object ids.
    """
    labels = segment.labels
    if labels is None or not len(labels):
        raise InputError(f"segment {segment.name!r} has no ground truth to plot states against")
    assert labels.object_ids is not None
    matched = np.stack([match_tracks_to_gt(labels, t) >= 0 for t in tracks_by_tracker.values()]
                       ) if tracks_by_tracker else np.ones((1, len(labels)), bool)
    speed = np.linalg.norm(_motion(labels.speed), axis=1)
    ids = np.asarray(labels.object_ids, dtype=str)
    ranked = []
    for oid in np.unique(ids):
        rows = ids == oid
        top = float(speed[rows].max())
        ranked.append((top < min_speed_mps, -int(matched[:, rows].sum(axis=1).min()), -top, oid,
                       int(labels.types[np.flatnonzero(rows)[0]])))
    ranked.sort()
    # One object per class first (the best-ranked of each), then the rest by rank.
    first: dict[int, str] = {}
    for r in ranked:
        first.setdefault(r[4], str(r[3]))
    chosen = [str(r[3]) for r in ranked if str(r[3]) in first.values()]
    chosen += [str(r[3]) for r in ranked if str(r[3]) not in chosen]
    return chosen[:num_objects]


def plot_state_over_time(segment: Segment, tracks_by_tracker: Mapping[str, BoxTable],
                         path: str | Path, num_objects: int = 3,
                         object_ids: Sequence[str] | None = None) -> Path:
    """Ground-truth vs estimated speed and acceleration magnitude over time for a few objects.

    One row per object (picked by :func:`select_objects` unless given), columns ‖v‖ (m/s) and
    ‖a‖ (m/s²) against time since the segment's first frame; ground truth in black, each
    tracker in its colour; gaps where the tracker has no match.

    Args:
        segment: the segment, with labels.
        tracks_by_tracker: tracker name -> its tracks of this segment.
        path: the PNG to write.
        num_objects: how many objects to show.
        object_ids: the gt ids to show instead of picking.

    Returns:
        ``path``.
    """
    ids = list(object_ids) if object_ids is not None else select_objects(
        segment, tracks_by_tracker, num_objects)
    labels = segment.labels
    if labels is None or not ids:
        raise InputError(f"segment {segment.name!r} has no ground truth to plot states against")
    assert labels.object_ids is not None
    matches = {name: match_tracks_to_gt(labels, t) for name, t in tracks_by_tracker.items()}
    t0 = segment.timestamps_micros[0]
    fig = Figure(figsize=(11.0, 2.6 * len(ids) + 0.8))
    axes = fig.subplots(len(ids), 2, squeeze=False, sharex=True)
    for r, oid in enumerate(ids):
        rows = np.flatnonzero(labels.object_ids == oid)
        if not len(rows):
            raise InputError(f"object {oid!r} is not in the labels of segment {segment.name!r}")
        time_s = (labels.timestamps_micros[rows] - t0) / 1e6
        cls = CLASS_TITLES.get(ObjectType(int(labels.types[rows[0]])).key, "object")
        for c, (attr, unit, what) in enumerate((("speed", "m/s", "speed ‖v‖"),
                                                 ("accel", "m/s²", "acceleration ‖a‖"))):
            ax = axes[r, c]
            gt_mag = np.linalg.norm(_motion(getattr(labels, attr)[rows]), axis=1)
            ax.plot(time_s, gt_mag, color="k", lw=2.0, label="ground truth")
            for k, (name, tracks) in enumerate(tracks_by_tracker.items()):
                m = matches[name][rows]
                est = np.full(len(rows), np.nan)
                ok = m >= 0
                est[ok] = np.linalg.norm(_motion(getattr(tracks, attr)[m[ok]]), axis=1)
                ax.plot(time_s, est, color=TRACKER_COLORS[k % len(TRACKER_COLORS)], lw=1.3,
                        label=name)
            ax.set_ylabel(f"{what} ({unit})")
            ax.set_title(f"{cls} {oid}: {what}", fontsize=9)
            ax.grid(True, color="0.9", lw=0.6)
            ax.set_ylim(bottom=0.0)
    for c in range(2):
        axes[-1, c].set_xlabel("time (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"Ground truth vs estimated state - segment {segment.name}\n(tracks matched to "
                 "gt per frame by nearest centre within a gate; gaps: no matched track)",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _bin_labels(edges: tuple[float, float] | None) -> list[str]:
    if edges is None:
        return list(SPEED_BINS)
    lo, hi = edges
    return [f"static\n< {lo:g} m/s", f"slow\n{lo:g}-{hi:g} m/s", f"fast\n≥ {hi:g} m/s", "all"]


def plot_motp_by_speed(results: Mapping[str, Mapping[str, Any]], path: str | Path,
                       states: Sequence[str] = ("velocity", "acceleration"),
                       speed_bins_mps: Mapping[str, tuple[float, float]] | None = None) -> Path:
    """MOTP_S by the gt's speed bin per tracker: grouped bars, one panel per class and state.

    Args:
        results: tracker name -> eval JSON dict (DESIGN §4).
        path: the PNG to write.
        states: which MOTP_S states to show, one row of panels each (first: velocity).
        speed_bins_mps: class key -> (static below, fast from) speed thresholds, to print the
            bins' ranges under their names (e.g. from the evaluation config); None: names only.

    Returns:
        ``path``.
    """
    classes = [c for c in present_classes(results)
               if any(c in r.get("classes", {}) for r in results.values())]
    if not classes:
        raise InputError("no class has results to plot")
    units = {"velocity": "m/s", "acceleration": "m/s²", "position": "m"}
    fig = Figure(figsize=(4.6 * len(classes) + 0.6, 3.6 * len(states) + 0.6))
    axes = fig.subplots(len(states), len(classes), squeeze=False)
    n = len(results)
    width = 0.8 / max(n, 1)
    x = np.arange(len(SPEED_BINS))
    for r, state in enumerate(states):
        for c, cls in enumerate(classes):
            ax = axes[r, c]
            for k, (name, res) in enumerate(results.items()):
                values = [metric_value(res, name, cls, "motp_s", state, b) for b in SPEED_BINS]
                heights = np.array([np.nan if v is None else v for v in values])
                xs = x - 0.4 + width * (k + 0.5)
                bars = ax.bar(xs, np.nan_to_num(heights), width * 0.92, label=name,
                              color=TRACKER_COLORS[k % len(TRACKER_COLORS)])
                for bar, h in zip(bars, heights, strict=True):
                    label = "n/a" if np.isnan(h) else f"{h:.2f}"
                    ax.annotate(label, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                                xytext=(0, 2), textcoords="offset points", ha="center",
                                va="bottom", fontsize=6.5)
            ax.set_xticks(x, _bin_labels(None if speed_bins_mps is None
                                         else speed_bins_mps.get(cls)))
            ax.set_ylabel(f"MOTP_{state} ({units.get(state, '')}), lower is better", fontsize=8)
            ax.set_title(f"{CLASS_TITLES.get(cls, cls)}: MOTP_{state} by gt speed", fontsize=9)
            ax.grid(True, axis="y", color="0.9", lw=0.6)
            ax.set_axisbelow(True)
            ax.margins(y=0.15)
    axes[0, 0].legend(fontsize=8, loc="upper left")
    level = next((r.get("level") for r in results.values() if isinstance(r, Mapping)), None)
    fig.suptitle("Mean state error of matched pairs by ground-truth speed bin"
                 + (f" (LEVEL_{level})" if level is not None else ""), fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
