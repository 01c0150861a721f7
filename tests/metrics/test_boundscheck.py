"""The compiled kernels under numba's bounds checking (numba does not check indices by default,
so an undersized buffer would corrupt memory silently)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_metric_tests_pass_with_bounds_checking(tmp_path):
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
         "tests/metrics/test_matching.py", "tests/metrics/test_parity.py",
         "tests/metrics/test_properties.py", "tests/metrics/test_evaluate.py",
         "tests/metrics/test_class_ids.py", "tests/metrics/test_waymo_cases.py",
         "tests/geometry/test_iou.py"],
        cwd=root, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
