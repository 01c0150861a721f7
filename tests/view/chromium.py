"""Headless Chromium from Debian (``make browser-deps``) for the replay page's browser tests."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--window-size=1400,900", "--virtual-time-budget=30000"]
_REPORT = re.compile(r'<pre id="sttrack-test"[^>]*>(.*?)</pre>', re.S)


def available() -> bool:
    """Whether the Debian chromium binary is installed."""
    return Path(CHROMIUM).exists()


def _run(page: Path, query: str, extra: list[str], timeout_s: float) -> str:
    with tempfile.TemporaryDirectory(prefix="sttrack-chromium-") as profile:
        done = subprocess.run(
            [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *extra,
             f"{page.resolve().as_uri()}?{query}"],
            capture_output=True, text=True, timeout=timeout_s, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"chromium exited {done.returncode}: {done.stderr[-2000:]}")
    return done.stdout


def run_test_hook(page: Path, actions: list[str], timeout_s: float = 120.0) -> dict[str, Any]:
    """Opens the page with ``?test=...``, runs the actions through its UI, returns its report."""
    dom = _run(page, "test=" + ",".join(actions), ["--dump-dom"], timeout_s)
    match = _REPORT.search(dom)
    if match is None or not match.group(1).strip():
        raise RuntimeError("the page wrote no test report (did its script fail?)")
    return json.loads(html.unescape(match.group(1)))


def screenshot(page: Path, query: str, png: Path, timeout_s: float = 120.0) -> None:
    """Saves a 1400 x 900 screenshot of the page opened with a query string."""
    _run(page, query, [f"--screenshot={png.resolve()}"], timeout_s)
