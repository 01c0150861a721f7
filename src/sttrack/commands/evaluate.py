"""``sttrack eval``: evaluate a tracks folder against a dataset folder's labels (DESIGN §4, §5)."""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from pathlib import Path

import click

BLAS_THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Sets ``OPENBLAS_NUM_THREADS=1`` while the command runs, unless the user has set it.

    Evaluation does no BLAS work, but numpy and scipy each load an OpenBLAS whose worker threads
    burn ~0.05-0.1 CPU s each just after start-up (benchmarks/RESULTS.md, evaluation). The
    variable counts only when a BLAS library loads: it must be set before numpy is first
    imported (so this module imports numpy only inside the command) and it is removed again
    afterwards, so that a caller running ``main`` in its own process keeps its environment.
    """
    if BLAS_THREADS_VARIABLE in os.environ:
        yield
        return
    os.environ[BLAS_THREADS_VARIABLE] = "1"
    try:
        yield
    finally:
        os.environ.pop(BLAS_THREADS_VARIABLE, None)


@click.command("eval")
@click.option("--data", "data_dir", required=True, type=click.Path(path_type=Path),
              help="Dataset folder with labels/ and poses/.")
@click.option("--tracks", "tracks_dir", required=True, type=click.Path(path_type=Path),
              help="Tracks folder: one <segment>.parquet per segment.")
@click.option("--level", type=click.Choice(["1", "2"]), default="2", show_default=True,
              help="Difficulty level: LEVEL_1 or LEVEL_2.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Write the metrics (fractions, DESIGN §4) to this JSON file.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Evaluate segments in this many processes.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="TOML file with EvalConfig thresholds (section [eval] or top level).")
@click.option("--ranges/--no-ranges", default=False, show_default=True,
              help="Also print the tables per range bin (0-30, 30-50, 50+ m).")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Progress bars on stderr.")
def eval_command(data_dir: Path, tracks_dir: Path, level: str, json_path: Path | None,
                 workers: int, config_path: Path | None, ranges: bool, progress: bool) -> None:
    """Evaluate tracks: MOTA/S-MOTA (101-cutoff sweep), MOTP_S, IDF1, HOTA per class."""
    with _single_threaded_blas():
        _evaluate(data_dir, tracks_dir, level, json_path, workers, config_path, ranges, progress)


def _evaluate(data_dir: Path, tracks_dir: Path, level: str, json_path: Path | None,
              workers: int, config_path: Path | None, ranges: bool, progress: bool) -> None:
    from sttrack.commands._common import write_json_atomic
    from sttrack.metrics import EvalConfig, EvalWarning, evaluate_folder, format_tables

    config = EvalConfig()
    if config_path is not None:
        import tomllib

        with config_path.open("rb") as f:
            has_section = "eval" in tomllib.load(f)
        config = EvalConfig.from_toml(config_path, section="eval" if has_section else None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EvalWarning)
        result = evaluate_folder(data_dir, tracks_dir, level=int(level), workers=workers,
                                 progress=progress, config=config)
    for w in caught:
        if issubclass(w.category, EvalWarning):
            click.echo(f"sttrack: warning: {w.message}", err=True)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    click.echo(format_tables(result), nl=False)
    if ranges:
        from sttrack.metrics.evaluate import EvalResult

        for b, name in enumerate(config.range_bin_names()):
            sub = EvalResult(result.level, config, result.clear[:, [b + 1]], None,
                             result.identity, result.hota, result.num_segments)
            click.echo(f"\nRange {name} m\n{format_tables(sub)}", nl=False)
    if json_path is not None:
        write_json_atomic(json_path, result.to_json())
