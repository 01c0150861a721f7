"""Benchmark: ``sttrack view`` — writing the replay files, and drawing the page in a browser.

    .venv/bin/python benchmarks/bench_view.py [--frames 200] [--objects 100 300] [--work DIR]

Synthetic segments (the view tests' generator: an ego turning among ``objects`` moving and
parked objects; labels, detections and two noisy trackers, so about 3.7 boxes per object per
frame). Per size: the time to write the HTML and the MCAP (one process, including the event
replay and, for the first, the best-cutoff evaluation), their sizes, and in headless Chromium
(``make browser-deps``; software rendering) the time from page start to the first frame drawn
and the mean time per frame of stepping through every frame (draw, time line, side panel).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.view import chromium  # noqa: E402
from tests.view.conftest import synthetic_segment  # noqa: E402

from sttrack.data.io import DatasetFolder, write_table  # noqa: E402
from sttrack.data.schema import TableKind  # noqa: E402
from sttrack.view.run import write_views  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--objects", type=int, nargs="+", default=[100, 300])
    parser.add_argument("--work", type=Path, default=None)
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_view_"))
    print("| objects | boxes/frame drawn | write html (s) | html (MB) | write mcap (s) | mcap (MB) "
          "| page ready (ms) | ms/frame stepping |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.objects:
        root = work / f"n{n}"
        folder = DatasetFolder(root / "data")
        segment, tracks = synthetic_segment("bench", args.frames, seed=n, n_obj=n)
        folder.write_segment(segment)
        roots = {}
        for name, table in tracks.items():
            write_table(root / name / "bench.parquet", TableKind.TRACKS, "bench", table)
            roots[name] = root / name
        t0 = time.perf_counter()
        write_views(folder.root, roots, root / "html", formats=["html"])
        t_html = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_views(folder.root, roots, root / "mcap", formats=["mcap"])
        t_mcap = time.perf_counter() - t0
        page = root / "html" / "bench.html"
        mcap = root / "mcap" / "bench.mcap"
        ready = per_frame = boxes = float("nan")
        if chromium.available():
            report = chromium.run_test_hook_real_time(page, ["bench"])
            ready = report["readyMs"]
            per_frame = report["steps"][0]["msPerFrame"]
            boxes = report["steps"][0]["boxesPerFrame"]
        print(f"| {n} | {boxes:.0f} | {t_html:.2f} | {page.stat().st_size / 1e6:.2f} | {t_mcap:.2f} "
              f"| {mcap.stat().st_size / 1e6:.2f} | {ready:.0f} | {per_frame:.2f} |")


if __name__ == "__main__":
    main()
