"""Helpers shared by the sub-commands: output folders, JSON writing, worker pools."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from sttrack.data.io import atomic_open
from sttrack.errors import InputError

T = TypeVar("T")
R = TypeVar("R")


def fresh_output_dir(path: str | Path, *, create: bool = True) -> Path:
    """Checks that an output folder is absent or empty, and creates it.

    Args:
        path: the folder.
        create: False: only check (the caller creates it once its inputs are known good, so that
            a command that fails on them leaves no folder behind).

    Raises:
        InputError: if it exists and is not empty (we never mix old and new results).
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError("output exists and is not a folder", path=path)
        if any(path.iterdir()):
            raise InputError("output folder exists and is not empty; choose a new one or "
                             "remove it", path=path)
    if create:
        path.mkdir(parents=True, exist_ok=True)
    return path


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Writes JSON under a temporary name in the target folder, then renames it."""
    with atomic_open(path) as f:
        json.dump(data, f, indent=2, sort_keys=False)
        f.write("\n")


def parallel_map(fn: Callable[[T], R], items: Iterable[T], workers: int) -> Iterator[R]:
    """Maps ``fn`` over ``items`` in order, in ``workers`` processes (1: in this process)."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        yield from map(fn, items)
        return
    from concurrent.futures import ProcessPoolExecutor  # not imported by one-process runs

    with ProcessPoolExecutor(max_workers=min(workers, len(items))) as pool:
        yield from pool.map(fn, items)
