"""The test command cosmic-ray runs for each mutant (see mutation/run.py).

numba caches compiled functions on disk keyed by their own source file only: a caller compiled
against an unmutated callee in another module keeps the old callee inlined. So every mutant gets
a fresh cache directory: a copy of the warm cache of the unmutated tree with every entry of the
mutated module and of the modules that import it (transitively) removed; the rest stays valid.

The tests run in stages (``+`` between them): pytest starts once per stage and the next stage
runs only when this one passed, so a mutant killed by the first (fast) stage never pays for
importing and collecting the slow ones (torch, the pinned-accuracy runs). The stages share the
mutant's numba cache, so what the first stage compiled is not compiled again.

Usage: python mutation/pytest_mutant.py --warm DIR --stale geometry/iou [...] -- STAGE [+ STAGE ...]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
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
    with tempfile.TemporaryDirectory(prefix="numba-mutant-") as tmp:
        cache = Path(tmp) / "cache"
        if os.environ.get("MUTATION_BASELINE") == "1":
            cache = args.warm  # the unmutated run fills the warm cache itself
        else:
            fresh_cache(args.warm, args.stale, cache)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
               "PYTHONPATH": os.pathsep.join([str(tree / "src"), str(tree)])}
        for stage in filter(None, stages):
            # --timeout=0: cosmic-ray's per-mutant timeout governs, not pytest-timeout's 600 s per
            # test (a cold numba compile of the pinned runs at nice 15 on a loaded machine is longer)
            cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                   "-p", "no:randomly", "--timeout=0", *stage]
            status = subprocess.run(cmd, env=env, check=False).returncode
            if status != 0:
                return status
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
