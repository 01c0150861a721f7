"""Benchmark: ``sttrack eval`` (101 cutoffs, MOTA + S-MOTA + MOTP_S + IDF1/HOTA, all classes) versus
py-motmetrics (MOTA of one class at one cutoff, centre-distance matrices), whole process each.

    .venv/bin/python benchmarks/bench_eval.py [--segments 12] [--frames 200] [--objects 100]
        [--workers 1] [--work DIR] [--skip-motmetrics] [--compare-src OLD/src]

Synthetic data (no simulator): per segment ``objects`` gts visible at a time on average
(vehicles, pedestrians, cyclists moving at constant velocity), one noisy track box per visible
gt with probability 0.9 and occasional id switches, plus clutter false positives, so ~100 gt and
~100 track boxes per frame.

``--compare-src`` also times another source tree of the package (e.g. the ``src`` of
``git archive <commit> src | tar -x -C /tmp/old``), interleaved with the others, for a
before/after measurement under the same load.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MOTMETRICS_SCRIPT = r"""
import sys, numpy as np, pandas as pd, pyarrow.parquet as pq, motmetrics as mm
from pathlib import Path
data, tracks = Path(sys.argv[1]), Path(sys.argv[2])
cutoff, max_dist = 0.5, 2.0
acc = mm.MOTAccumulator(auto_id=True)
offset = 0
for lab_path in sorted((data / "labels").glob("*.parquet")):
    lab = pq.read_table(lab_path).to_pandas()
    trk = pq.read_table(tracks / lab_path.name).to_pandas()
    lab = lab[(lab.type == 1) & (lab.num_lidar_points > 0)]
    trk = trk[(trk.type == 1) & (trk.score >= cutoff)].copy()
    # motmetrics 1.4 needs numeric ids; keep them distinct across segments.
    lab["oid"] = pd.factorize(lab.object_id)[0] + offset
    offset += 1_000_000
    trk["hid"] = pd.factorize(trk.object_id)[0] + offset
    offset += 1_000_000
    lab_by_t = dict(tuple(lab.groupby("timestamp_micros")))
    trk_by_t = dict(tuple(trk.groupby("timestamp_micros")))
    for t in sorted(set(lab_by_t) | set(trk_by_t)):
        g = lab_by_t.get(t, lab.iloc[:0])
        p = trk_by_t.get(t, trk.iloc[:0])
        gxy = g[["center_x", "center_y"]].to_numpy()
        pxy = p[["center_x", "center_y"]].to_numpy()
        d = np.sqrt(((gxy[:, None] - pxy[None]) ** 2).sum(-1))
        d[d > max_dist] = np.nan
        acc.update(g.oid.to_numpy(), p.hid.to_numpy(), d)
summary = mm.metrics.create().compute(acc, metrics=["mota"], name="vehicle")
print("motmetrics vehicle MOTA@0.5", float(summary["mota"].iloc[0]))
"""


def generate(root: Path, segments: int, frames: int, objects: int, seed: int = 0) -> None:
    """Writes a dataset folder and a tracks folder of synthetic segments."""
    from sttrack.data.io import BoxTable, DatasetFolder, Segment, write_table
    from sttrack.data.schema import TableKind
    from sttrack.geometry.transforms import make_pose

    rng = np.random.default_rng(seed)
    folder = DatasetFolder(root / "data")
    for s in range(segments):
        name = f"seg{s:04d}"
        n = int(objects / 0.6)
        types = rng.choice([1, 2, 4], n, p=[0.6, 0.3, 0.1])
        size = np.where(types[:, None] == 1, [4.6, 2.0, 1.7],
                        np.where(types[:, None] == 2, [0.9, 0.9, 1.8], [1.8, 0.7, 1.7]))
        start = rng.integers(-frames // 2, frames // 2, n)
        stop = start + int(frames * 0.75) * 2 // 2 + rng.integers(-10, 10, n)
        pos0 = rng.uniform(-70, 70, (n, 2))
        speed = np.where(types[:, None] == 1, 1.0, 0.3) * rng.normal(0, 4, (n, 2)) * (
            rng.uniform(size=(n, 1)) < 0.6)
        accel = rng.normal(0, 0.3, (n, 2))
        yaw = np.arctan2(speed[:, 1], speed[:, 0] + 1e-9)
        track_id = np.arange(n)
        next_id = n
        lab_rows, trk_rows = [], []
        for f in range(frames):
            t = 1_000_000 + f * 100_000
            dt = f * 0.1
            vis = np.flatnonzero((start <= f) & (f < stop))
            xy = pos0[vis] + speed[vis] * dt + 0.5 * accel[vis] * dt**2
            v = speed[vis] + accel[vis] * dt
            boxes = np.column_stack([xy, np.full(len(vis), 0.9), size[vis], yaw[vis]])
            pts = rng.integers(0, 200, len(vis))
            lab_rows.append((np.full(len(vis), t), vis, types[vis], boxes, v, accel[vis], pts))
            det = vis[rng.uniform(size=len(vis)) < 0.9]
            switch = rng.uniform(size=len(det)) < 0.003
            for o in det[switch]:
                track_id[o] = next_id
                next_id += 1
            k = np.searchsorted(vis, det)
            state_noise = np.where(types[det] == 1, 0.4, 0.15)
            noisy = boxes[k].copy()
            noisy[:, :2] += rng.normal(0, 0.15, (len(det), 2))
            noisy[:, 3:6] *= rng.normal(1, 0.03, (len(det), 3))
            noisy[:, 6] += rng.normal(0, 0.05, len(det))
            n_fp = rng.poisson(objects * 0.1)
            fp = np.column_stack([rng.uniform(-75, 75, (n_fp, 2)), np.full(n_fp, 0.9),
                                  np.tile([4.5, 2.0, 1.6], (n_fp, 1)), rng.uniform(-3, 3, n_fp)])
            trk_rows.append((
                np.full(len(det) + n_fp, t),
                np.r_[[f"t{i}" for i in track_id[det]], [f"fp{f}_{i}" for i in range(n_fp)]],
                np.r_[types[det], np.ones(n_fp, int)],
                np.vstack([noisy, fp]),
                np.r_[rng.beta(5, 2, len(det)), rng.beta(2, 5, n_fp)].astype(np.float32),
                np.vstack([v[k] + state_noise[:, None] * rng.normal(0, 1, (len(det), 2)),
                           np.zeros((n_fp, 2))]),
                np.vstack([accel[det] + state_noise[:, None] * rng.normal(0, 1, (len(det), 2)),
                           np.zeros((n_fp, 2))]),
            ))
        cat = [np.concatenate(c) for c in zip(*lab_rows, strict=True)]
        labels = BoxTable.from_columns(TableKind.LABELS, cat[0], cat[3], cat[2], speed=cat[4],
                                       accel=cat[5], object_ids=[f"g{i}" for i in cat[1]],
                                       num_lidar_points=cat[6])
        tc = [np.concatenate(c) for c in zip(*trk_rows, strict=True)]
        tracks = BoxTable.from_columns(TableKind.TRACKS, tc[0], tc[3], tc[2], object_ids=tc[1],
                                       scores=tc[4], speed=tc[5], accel=tc[6])
        ts = 1_000_000 + np.arange(frames, dtype=np.int64) * 100_000
        poses = np.stack([make_pose(0.0, 0.0, 0.0)] * frames)
        folder.write_segment(Segment(name, ts, poses, BoxTable.empty(TableKind.DETECTIONS),
                                     labels))
        write_table(root / "tracks" / f"{name}.parquet", TableKind.TRACKS, name, tracks)


def timed(cmd: list[str], repeat: int = 1, pythonpath: str | None = None
          ) -> tuple[float, float, str]:
    """Best wall and CPU (user + sys of the child) seconds of ``repeat`` runs, and stdout."""
    best_wall = best_cpu = float("inf")
    out = ""
    env = None if pythonpath is None else {**os.environ, "PYTHONPATH": pythonpath}
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        best_wall, best_cpu, out = min(best_wall, wall), min(best_cpu, cpu), proc.stdout
    return best_wall, best_cpu, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=12)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--objects", type=int, default=100)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--skip-motmetrics", action="store_true")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs each")
    ap.add_argument("--compare-src", type=Path, default=None,
                    help="also time the package found in this folder (put on PYTHONPATH)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_eval_"))
    if not (work / "tracks").is_dir():
        t0 = time.perf_counter()
        generate(work, args.segments, args.frames, args.objects)
        print(f"generated {args.segments} x {args.frames} frames in {time.perf_counter() - t0:.1f}"
              f" s under {work}", file=sys.stderr)
    import pyarrow.parquet as pq

    n_gt = sum(pq.read_metadata(p).num_rows for p in (work / "data" / "labels").glob("*.parquet"))
    n_tr = sum(pq.read_metadata(p).num_rows for p in (work / "tracks").glob("*.parquet"))
    frames = args.segments * args.frames
    print(f"boxes per frame: gt {n_gt / frames:.1f}, tracks {n_tr / frames:.1f}")
    sttrack = [sys.executable, "-m", "sttrack.cli", "eval", "--data", str(work / "data"),
               "--tracks", str(work / "tracks"), "--no-progress", "--workers", str(args.workers),
               "--json", str(work / "metrics.json")]
    timed(sttrack)  # warm the numba cache (compiled once per installation)
    other_src = str(args.compare_src.resolve()) if args.compare_src else None
    other_cmd = sttrack[:-1] + [str(work / "metrics_compare.json")]
    if other_src:
        timed(other_cmd, pythonpath=other_src)
    motmetrics = [sys.executable, "-c", MOTMETRICS_SCRIPT, str(work / "data"), str(work / "tracks")]
    load_before = os.getloadavg()[0]
    ours = theirs = other = (0.0, 0.0)
    for _ in range(args.repeat):  # interleaved, so that all see the same machine load
        w, c, out = timed(sttrack)
        ours = (min(ours[0], w) if ours[0] else w, min(ours[1], c) if ours[1] else c)
        if other_src:
            w, c, _ = timed(other_cmd, pythonpath=other_src)
            other = (min(other[0], w) if other[0] else w, min(other[1], c) if other[1] else c)
        if not args.skip_motmetrics:
            w, c, mm_out = timed(motmetrics)
            theirs = (min(theirs[0], w) if theirs[0] else w, min(theirs[1], c) if theirs[1] else c)
    print("\n".join(out.splitlines()[:6]))
    print(f"load average (1 min) {load_before:.1f} before, {os.getloadavg()[0]:.1f} after the "
          f"timed runs, on {os.cpu_count()} CPUs")
    print(f"sttrack eval (101 cutoffs, MOTA+S-MOTA+MOTP_S+IDF1+HOTA, 3 classes, "
          f"--workers {args.workers}): wall {ours[0]:.2f} s, cpu {ours[1]:.2f} s")
    if other_src:
        same = (work / "metrics.json").read_bytes() == (work / "metrics_compare.json").read_bytes()
        print(f"sttrack eval from {other_src}: wall {other[0]:.2f} s, cpu {other[1]:.2f} s "
              f"(metrics JSON {'identical' if same else 'DIFFERS'})")
    if not args.skip_motmetrics:
        print(mm_out.strip())
        print(f"py-motmetrics (1 cutoff, MOTA, vehicles only): wall {theirs[0]:.2f} s, "
              f"cpu {theirs[1]:.2f} s")
        print(f"ratio sttrack / motmetrics: wall {ours[0] / theirs[0]:.3f}, "
              f"cpu {ours[1] / theirs[1]:.3f}")
        if other_src:
            print(f"ratio {other_src} / motmetrics: wall {other[0] / theirs[0]:.3f}, "
                  f"cpu {other[1] / theirs[1]:.3f}")


if __name__ == "__main__":
    main()
