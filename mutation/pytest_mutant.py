"""The test command cosmic-ray runs for each mutant (see mutation/run.py).

numba caches compiled functions on disk keyed by their own source file only: a caller compiled
against an unmutated callee in another module keeps the old callee inlined. So every mutant gets
a fresh cache directory: a copy of the warm cache of the unmutated tree with every entry of the
mutated module and of the modules that import it (transitively) removed; the rest stays valid.

The bounds-checked pipeline of ``tests/test_boundscheck.py`` (``NUMBA_BOUNDSCHECK=1``) gets the
same treatment from a second warm cache (``--warm`` with ``-boundscheck`` appended), passed as
``STTRACK_BOUNDSCHECK_CACHE``: without it that stage compiled every kernel cold for each mutant
(~2 minutes).

The tests run in stages (``+`` between them): pytest starts once per stage and the next stage
runs only when this one passed, so a mutant killed by the first (fast) stage never pays for
importing and collecting the slow ones (torch, the pinned-accuracy runs). The stages share the
mutant's numba cache, so what the first stage compiled is not compiled again.

Usage: python mutation/pytest_mutant.py --warm DIR --stale geometry/iou [...] -- STAGE [+ STAGE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def fresh_cache(warm: Path, stale: list[str], dest: Path) -> None:
    """Copies the warm cache to ``dest`` without the entries of the ``stale`` modules.

    Args:
        warm: the warm numba cache of the unmutated tree (may be absent).
        stale: modules as ``package_dir/stem`` (e.g. ``geometry/iou``).
        dest: the new cache directory (created).
    """
    if warm.is_dir():
        shutil.copytree(warm, dest)
    else:
        dest.mkdir(parents=True)
    for module in stale:
        parent, stem = module.rsplit("/", 1)
        parent = parent.rsplit("/", 1)[-1]
        for sub in dest.glob(f"{parent}_*"):
            for entry in sub.glob(f"{stem}.*"):
                entry.unlink()


def main() -> int:
    """Runs pytest with a per-mutant numba cache; returns pytest's exit status."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--warm", type=Path, required=True)
    parser.add_argument("--stale", nargs="*", default=[])
    parser.add_argument("pytest_args", nargs=argparse.REMAINDER)
    args = parser.parse_args()
    stages: list[list[str]] = [[]]
    for arg in args.pytest_args:
        if arg == "+":
            stages.append([])
        elif arg != "--":
            stages[-1].append(arg)
    tree = Path.cwd()
    # tests/test_boundscheck.py compiles with NUMBA_BOUNDSCHECK=1 into a cache of its own
    checked_warm = args.warm.with_name(args.warm.name + "-boundscheck")
    with tempfile.TemporaryDirectory(prefix="numba-mutant-") as tmp:
        cache, checked = Path(tmp) / "cache", Path(tmp) / "boundscheck"
        if os.environ.get("MUTATION_BASELINE") == "1":
            cache, checked = args.warm, checked_warm  # the unmutated run fills the warm caches
            checked.mkdir(parents=True, exist_ok=True)
        else:
            fresh_cache(args.warm, args.stale, cache)
            fresh_cache(checked_warm, args.stale, checked)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
               "STTRACK_BOUNDSCHECK_CACHE": str(checked),
               "PYTHONPATH": os.pathsep.join([str(tree / "src"), str(tree)])}
        baseline = os.environ.get("MUTATION_BASELINE") == "1"
        limits = [] if baseline else stage_limits(args.warm)
        seconds = []
        for i, stage in enumerate(filter(None, stages)):
            # --timeout=0: the per-stage limit below governs, not pytest-timeout's 600 s per test
            # (a cold numba compile of the pinned runs at nice 15 on a loaded machine is longer)
            cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                   "-p", "no:randomly", "--timeout=0", *stage]
            t0 = time.perf_counter()
            status = run_stage(cmd, env, limits[i] if i < len(limits) else None)
            seconds.append(time.perf_counter() - t0)
            if status != 0:
                return status
        if baseline:  # a module without numba code leaves no cache folder behind
            args.warm.mkdir(parents=True, exist_ok=True)
            (args.warm / STAGE_TIMES).write_text(json.dumps(seconds) + "\n")
        return 0


STAGE_TIMES = "stage-seconds.json"
"""The baseline's wall time per stage, in the warm cache folder."""


def stage_limits(warm: Path, factor: float | None = None, slack_s: float = 60.0) -> list[float]:
    """Each stage's time limit; [] without a recorded baseline.

    The limit is ``factor`` (``MUTATION_TIMEOUT_FACTOR``, default 4) times the baseline's wall
    time of that stage plus ``slack_s``.

    cosmic-ray's own timeout covers the whole command (every stage, the pinned-accuracy runs
    included: ~25 min for metrics/matching.py), so a mutant that loops forever in the first
    stage's unit tests would hold the run that long; per stage it is stopped after ~1-2 min.
    """
    if factor is None:
        factor = float(os.environ.get("MUTATION_TIMEOUT_FACTOR", "4"))
    path = warm / STAGE_TIMES
    if not path.is_file():
        return []
    return [factor * t + slack_s for t in json.loads(path.read_text())]


def run_stage(cmd: list[str], env: dict[str, str], limit_s: float | None) -> int:
    """Runs one stage and returns its exit status.

    Past ``limit_s`` its whole process group is killed and 124 returned (a timeout counts as
    killed, as in cosmic-ray).
    """
    proc = subprocess.Popen(cmd, env=env, start_new_session=True)
    try:
        return proc.wait(timeout=limit_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        print(f"stage timed out after {limit_s:.0f} s: {' '.join(cmd[-3:])}", file=sys.stderr)
        return 124


if __name__ == "__main__":
    raise SystemExit(main())
