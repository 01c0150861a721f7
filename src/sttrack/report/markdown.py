"""The report folder: ``report.md`` with the paper's Tables I and II and the figures.

``write_report`` formats results that were computed elsewhere (``sttrack eval --json`` dicts and
tracks tables); it computes no metric. Every file is written atomically, PNGs first, so a
``report.md`` never links a missing figure.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sttrack.data.io import BoxTable, Segment, write_text_atomic
from sttrack.report import plots
from sttrack.report.tables import table_i, table_ii


def _slug(name: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.").lower()
    return slug or "tracker"


def pick_frame(segment: Segment, tracks: BoxTable | None = None, tail_s: float = 2.0) -> int:
    """A frame worth showing: the busiest one (most gt boxes, else tracks) once trails exist.

    Frames within the first ``tail_s`` are skipped when the segment is longer, so the BEV view
    has full trails; ties go to the earliest frame.
    """
    n = len(segment)
    if n == 0:
        raise ValueError(f"segment {segment.name!r} has no frames")
    table = segment.labels if segment.labels is not None and len(segment.labels) else tracks
    if table is None or not len(table):
        return n // 2
    counts = np.diff(np.searchsorted(table.timestamps_micros,
                                     np.append(segment.timestamps_micros,
                                               segment.timestamps_micros[-1] + 1)))
    start = int(np.searchsorted(segment.timestamps_micros,
                                segment.timestamps_micros[0] + tail_s * 1e6))
    start = start if start < n else 0
    return start + int(np.argmax(counts[start:]))


def write_report(
    out_dir: str | Path,
    results: Mapping[str, Mapping[str, Any]],
    segment: Segment,
    tracks_by_tracker: Mapping[str, BoxTable],
    extra_sections: Mapping[str, str] | Iterable[tuple[str, str]] | None = None,
    *,
    title: str = "Stateful tracking report",
    frame_index: int | None = None,
    speed_bins_mps: Mapping[str, tuple[float, float]] | None = None,
    replays: Iterable[tuple[str, str]] = (),
) -> Path:
    """Writes ``report.md``, the tables as text and the figures into a folder.

    Files: ``report.md``; ``table_i.txt`` and ``table_ii.txt`` (the terminal tables);
    ``bev_<tracker>.png`` (one per tracker, the same frame); ``state_over_time.png`` (when the
    segment has labels); ``motp_by_speed.png``.

    Args:
        out_dir: the report folder (created; files of the same name are replaced).
        results: tracker name -> eval JSON dict (DESIGN §4); rows in this order.
        segment: the segment shown in the BEV and state figures.
        tracks_by_tracker: tracker name -> its tracks of ``segment``.
        extra_sections: (title, Markdown body) sections appended at the end, e.g. how the
            numbers were produced and their run times.
        title: the report's title.
        frame_index: the BEV frame (default: :func:`pick_frame`).
        speed_bins_mps: class key -> (static below, fast from) thresholds printed under the
            MOTP bins (e.g. from the evaluation config).
        replays: (segment, path relative to ``out_dir``) of HTML replays already written there
            (``sttrack view``), linked from a section after the BEV figures.

    Returns:
        The path of ``report.md``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(tracks_by_tracker)
    if frame_index is None:
        frame_index = pick_frame(segment, tracks_by_tracker[names[-1]] if names else None)

    bev_files = []
    used: set[str] = set()
    for name in names:
        slug = _slug(name)
        while slug in used:
            slug += "_"
        used.add(slug)
        file = f"bev_{slug}.png"
        plots.plot_bev_scene(segment, tracks_by_tracker[name], frame_index, out / file,
                             tracker_name=name)
        bev_files.append((name, file))
    state_file = None
    if segment.labels is not None and len(segment.labels) and names:
        state_file = "state_over_time.png"
        plots.plot_state_over_time(segment, tracks_by_tracker, out / state_file)
    plots.plot_motp_by_speed(results, out / "motp_by_speed.png", speed_bins_mps=speed_bins_mps)
    write_text_atomic(out / "table_i.txt", table_i(results, fmt="text"))
    write_text_atomic(out / "table_ii.txt", table_ii(results, fmt="text"))

    levels = sorted({str(r.get("level")) for r in results.values() if r.get("level") is not None})
    level = f"LEVEL_{'/'.join(levels)}" if levels else "the evaluation's level"
    t_s = (segment.timestamps_micros[frame_index] - segment.timestamps_micros[0]) / 1e6
    lines = [
        f"# {title}", "",
        f"Trackers: {', '.join(results)}. Metrics at {level}; higher is better where marked ↑, "
        "lower where marked ↓; the best value of each column is bold.", "",
        "## Table I: association (percent)", "",
        "S-MOTA counts a match only if the velocity and acceleration errors are also below the "
        "class thresholds (paper §III-E); FP, Miss and Mismatch are fractions of the ground-truth "
        "objects at MOTA's best score cutoff.", "",
        table_i(results).rstrip(), "",
        "## Table II: state errors (MOTP_S)", "",
        "Mean L2 error of velocity (m/s) and acceleration (m/s²) over matched pairs, by the "
        "ground truth's speed (static / slow / fast / all); |MOTP| counts large errors.", "",
        table_ii(results).rstrip(), "",
        "## MOTP by speed bin", "",
        "![MOTP_velocity and MOTP_acceleration by speed bin](motp_by_speed.png)", "",
        f"## One scene in bird's-eye view: segment `{segment.name}`, frame {frame_index} "
        f"(t = {t_s:.1f} s)", "",
        "Vehicle frame (x forward, y left); ground truth dashed grey, tracks coloured by id with "
        "velocity arrows (1 s of motion) and 2 s trails, detections as crosses, ego in black.", "",
    ]
    for name, file in bev_files:
        lines += [f"### {name}", "", f"![{name} tracks in BEV]({file})", ""]
    replays = list(replays)
    for _, file in replays:
        if not (out / file).is_file():
            raise ValueError(f"replay {file} is not in {out}: report.md never links a missing file")
    if replays:
        lines += ["## Replay", "",
                  "Self-contained HTML pages (open in a browser, no network needed): every frame "
                  "of the segment in bird's-eye view with ground truth, detections and every "
                  "tracker's tracks, hover for id, score, speed and acceleration, and the id "
                  "switches, false positives and misses of MOTA's best cutoff on the time line.",
                  ""]
        lines += [f"* [segment `{name}`]({file})" for name, file in replays] + [""]
    if state_file is not None:
        lines += ["## Ground truth vs estimated speed and acceleration", "",
                  "A few well-tracked moving objects of the same segment; tracks are matched to "
                  "the ground truth per frame by nearest centre within a gate.", "",
                  f"![state over time]({state_file})", ""]
    sections = (list(extra_sections.items()) if isinstance(extra_sections, Mapping)
                else list(extra_sections or []))
    for heading, body in sections:
        lines += [f"## {heading}", "", body.rstrip(), ""]
    report = out / "report.md"
    write_text_atomic(report, "\n".join(lines))
    return report
