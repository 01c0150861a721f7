"""Simulator throughput: simulated frames per second in one process, against the Parquet write of
the same segments (the baseline measured in the same run), and a --workers split end to end.

Usage: python benchmarks/bench_simulate.py [--segments 10] [--frames 200] [--split 20] [--workers 2]
       python benchmarks/bench_simulate.py --compare-src OLD/src [--repeat 3] [--segments 5]

``--compare-src`` alternates child processes of this script on another source tree (e.g. a
``git archive`` export of an older commit) and on this checkout's ``src``, ``--repeat`` times, and
prints both trees' one-process frames/s of CPU time and their ratio (the same load for both).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sttrack.data.io import DatasetFolder
from sttrack.data.simulate import SimConfig, scene_seed, simulate_dataset, simulate_segment


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--segments", type=int, default=10)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--split", type=int, default=20, help="segments of the --workers run (0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--detector", default="strong")
    ap.add_argument("--compare-src", type=Path, default=None,
                    help="another tree's src folder: alternate it with this checkout's src")
    ap.add_argument("--repeat", type=int, default=3, help="alternations of --compare-src")
    args = ap.parse_args()
    if args.compare_src is not None:
        _compare(args)
        return
    cfg = SimConfig.for_profile(args.detector, frames=args.frames)
    simulate_segment("warm-up", 0, cfg)  # numba compilation / cache load

    segments = []
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for i in range(args.segments):
        segments.append(simulate_segment(f"b{i:04d}", scene_seed(99, i), cfg))
    sim_wall, sim_cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    frames = args.segments * args.frames
    rows = sum(len(s.detections) + (len(s.labels) if s.labels is not None else 0) for s in segments)

    tmp = Path(tempfile.mkdtemp(prefix="bench-sim-"))
    try:
        folder = DatasetFolder(tmp / "data")
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for seg in segments:
            folder.write_segment(seg)
        io_wall, io_cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        print(f"simulate_segment: {frames} frames ({rows} label+detection rows) in {sim_wall:.2f} s "
              f"wall / {sim_cpu:.2f} s CPU -> {frames / sim_wall:.0f} frames/s wall, "
              f"{frames / sim_cpu:.0f} frames/s CPU (one process)")
        print(f"baseline, Parquet write of the same segments: {io_wall:.2f} s wall / {io_cpu:.2f} s "
              f"CPU -> {frames / io_wall:.0f} frames/s wall")
        print(f"ratio simulate / write (frames/s, wall): {io_wall / sim_wall:.2f}x")
        if args.split:
            wall0 = time.perf_counter()
            simulate_dataset(tmp / "split", scenes=args.split, frames=args.frames, seed=1,
                             detector=args.detector, workers=args.workers, progress=False)
            split_wall = time.perf_counter() - wall0
            per = split_wall / args.split
            print(f"simulate_dataset --workers {args.workers}: {args.split} segments x {args.frames} "
                  f"frames in {split_wall:.2f} s (incl. pool start and writes) -> 200 segments in "
                  f"~{200 * per:.0f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _compare(args: argparse.Namespace) -> None:
    """Alternates child runs on ``--compare-src`` and on this checkout's src."""
    trees = {"compare": args.compare_src.resolve(), "this": Path(__file__).resolve().parents[1] / "src"}
    cmd = [sys.executable, __file__, "--segments", str(args.segments), "--frames", str(args.frames),
           "--split", "0", "--detector", args.detector]
    fps: dict[str, list[float]] = {name: [] for name in trees}
    for _ in range(args.repeat):
        for name, src in trees.items():
            env = dict(os.environ, PYTHONPATH=str(src))
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
            fps[name].append(float(re.search(r"(\d+) frames/s CPU", out).group(1)))  # type: ignore[union-attr]
            print(f"{name} ({src}): {out.splitlines()[0]}", flush=True)
    ratios = [b / a for a, b in zip(fps["compare"], fps["this"], strict=True)]
    print(f"frames/s CPU, compare: {fps['compare']}, this: {fps['this']}; ratio this / compare "
          f"{min(ratios):.2f}-{max(ratios):.2f}x (load average {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
