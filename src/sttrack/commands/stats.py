"""``sttrack stats``: realism statistics of a labelled dataset folder (issue 2 item 5)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("stats")
@click.option("--data", "data", required=True, type=click.Path(path_type=Path),
              help="Labelled dataset folder (labels/, detections/, poses/).")
@click.option("--json", "json_path", type=click.Path(path_type=Path, dir_okay=False),
              default=None, help="Also write the statistics as JSON to this file.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def stats(data: Path, json_path: Path | None, quiet: bool) -> None:
    """Print realism statistics: motion, the world's shape, label errors, detector quality."""
    from sttrack.commands._common import write_json_atomic
    from sttrack.data.stats import compute_stats, format_stats

    result = compute_stats(data, progress=not quiet)
    click.echo(format_stats(result), nl=False)
    if json_path is not None:
        write_json_atomic(json_path, result)
