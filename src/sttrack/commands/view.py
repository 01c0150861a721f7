"""``sttrack view``: an HTML replay and an MCAP file (Foxglove) per segment.

Both show the evaluation's id switches, false positives and misses at MOTA's best cutoff.
"""

from __future__ import annotations

import time
from pathlib import Path

import click


def parse_tracks_option(values: tuple[str, ...]) -> dict[str, Path]:
    """``NAME=FOLDER`` (or a bare ``FOLDER``, named after it) per ``--tracks``.

    Raises:
        InputError: a repeated or empty name, naming ``--tracks``.
    """
    from sttrack.errors import InputError

    out: dict[str, Path] = {}
    for v in values:
        name, sep, folder = v.partition("=")
        if not sep:
            name, folder = Path(v).name, v
        name = name.strip()
        if not name or not folder:
            raise InputError(f"{v!r} is not NAME=TRACKS", path="--tracks")
        if name in out:
            raise InputError(f"tracker name {name!r} given twice", path="--tracks")
        out[name] = Path(folder)
    return out


@click.command("view")
@click.option("--data", "data_dir", required=True, type=click.Path(path_type=Path),
              help="Dataset folder (labels/ for the events, detections/, poses/).")
@click.option("--tracks", "tracks", multiple=True, metavar="NAME=TRACKS",
              help="A tracks folder and the name it is shown under; repeat to compare trackers.")
@click.option("--segment", "segments", multiple=True, metavar="S",
              help="Segment to replay (repeatable; default: every segment of --data).")
@click.option("--frames", "frames", default=None, metavar="A:B",
              help="Frame range, 0-based, B excluded (e.g. 50:150, :100, 120:).")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path),
              help="Output folder: <segment>.html and <segment>.mcap are written into it.")
@click.option("--format", "formats", default="html,mcap", show_default=True,
              help="Comma-separated outputs: html, mcap.")
@click.option("--level", type=click.Choice(["1", "2"]), default="2", show_default=True,
              help="Difficulty level of the events.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Processes for the evaluation that finds each tracker's best cutoffs.")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Progress bar on stderr.")
def view(data_dir: Path, tracks: tuple[str, ...], segments: tuple[str, ...], frames: str | None,
         out: Path, formats: str, level: str, workers: int, progress: bool) -> None:
    """Write a self-contained HTML replay and an MCAP file (Foxglove) per segment."""
    from sttrack.view.run import write_views
    from sttrack.view.scene import parse_frame_range

    start = time.perf_counter()
    written = write_views(data_dir, parse_tracks_option(tracks), out,
                          segments=list(segments) or None, frames=parse_frame_range(frames),
                          formats=[f.strip() for f in formats.split(",") if f.strip()],
                          level=int(level), workers=workers, progress=progress)
    for path in written:
        click.echo(str(path))
    click.echo(f"wrote {len(written)} file(s) to {out} ({time.perf_counter() - start:.1f} s)",
               err=True)
