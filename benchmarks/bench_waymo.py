"""Throughput of the Waymo v1 Objects reader/writer against protobuf and Parquet baselines.

Usage: .venv/bin/python benchmarks/bench_waymo.py [--segments 20] [--frames 200] [--objects 50]

Baselines measured in the same run: the reader through protobuf's field access (``fast=False``),
protobuf's own parse of the same bytes without any field access (``Objects.FromString``), and our
Parquet tracks writer/reader on the same rows.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from sttrack.data.io import BoxTable, read_table, write_table
from sttrack.data.schema import TableKind
from sttrack.data.waymo import proto, read_objects, write_objects


def _tracks(frames: int, objects: int, rng: np.random.Generator) -> BoxTable:
    n = frames * objects
    ts = np.repeat(1_550_000_000_000_000 + np.arange(frames) * 100_000, objects)
    boxes = np.column_stack([rng.uniform(-75, 75, (n, 2)), rng.uniform(0, 2, n),
                             rng.uniform(0.5, 5, (n, 3)), rng.uniform(-np.pi, np.pi, n)])
    speed = rng.normal(0, 5, (n, 2))
    speed[rng.random(n) < 0.1] = np.nan  # some null motion
    return BoxTable.from_columns(TableKind.TRACKS, ts, boxes, rng.integers(1, 5, n),
                                 object_ids=[str(i) for i in np.tile(np.arange(objects), frames)],
                                 scores=rng.random(n).astype(np.float32), speed=speed,
                                 accel=rng.normal(0, 1, (n, 2)))


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--segments", type=int, default=20)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--objects", type=int, default=50)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    tables = {f"seg{i:03d}": _tracks(args.frames, args.objects, rng) for i in range(args.segments)}
    n = sum(len(t) for t in tables.values())
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        path = tmp_path / "tracks.bin"
        t_write = best_of(lambda: write_objects(path, tables))
        data = path.read_bytes()
        t_read = best_of(lambda: read_objects(path))
        t_read_pb = best_of(lambda: read_objects(path, fast=False))
        t_parse = best_of(lambda: proto.Objects.FromString(data))

        def write_parquet() -> None:
            for name, t in tables.items():
                write_table(tmp_path / "pq" / f"{name}.parquet", TableKind.TRACKS, name, t)

        t_pq_write = best_of(write_parquet)
        t_pq_read = best_of(lambda: [read_table(tmp_path / "pq" / f"{name}.parquet", TableKind.TRACKS)
                                     for name in tables])
    mb = len(data) / 1e6
    print(f"objects: {n} ({args.segments} segments x {args.frames} frames x {args.objects}), "
          f".bin {mb:.1f} MB")
    rows = [
        ("write_objects (export-waymo)", t_write),
        ("read_objects (import-waymo --detections)", t_read),
        ("baseline: read_objects(fast=False), protobuf field access", t_read_pb),
        ("baseline: protobuf Objects.FromString only (no field access)", t_parse),
        ("baseline: Parquet tracks write (write_table)", t_pq_write),
        ("baseline: Parquet tracks read (read_table)", t_pq_read),
    ]
    print("| step | s | objects/s | us/object |")
    print("|---|---:|---:|---:|")
    for name, t in rows:
        print(f"| {name} | {t:.3f} | {n / t:,.0f} | {1e6 * t / n:.2f} |")
    print(f"protobuf reader / compiled reader = {t_read_pb / t_read:.1f}x; "
          f"read_objects / FromString = {t_read / t_parse:.1f}x; "
          f"write_objects / Parquet write = {t_write / t_pq_write:.1f}x; "
          f"read_objects / Parquet read = {t_read / t_pq_read:.1f}x")


if __name__ == "__main__":
    main()
