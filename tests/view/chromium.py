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
_BINARY = "/usr/lib/chromium/chromium"
"""Debian's binary behind the /usr/bin/chromium wrapper script (which does not keep fds 3, 4)."""
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--window-size=1400,900"]
VIRTUAL_TIME = ["--virtual-time-budget=30000"]
"""Deterministic: the page's timers and promises run in virtual time (its clock reads 0 ms)."""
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
    dom = _run(page, "test=" + ",".join(actions), [*VIRTUAL_TIME, "--dump-dom"], timeout_s)
    match = _REPORT.search(dom)
    if match is None or not match.group(1).strip():
        raise RuntimeError("the page wrote no test report (did its script fail?)")
    return json.loads(html.unescape(match.group(1)))


def screenshot(page: Path, query: str, png: Path, timeout_s: float = 120.0) -> None:
    """Saves a 1400 x 900 screenshot of the page opened with a query string."""
    _run(page, query, [*VIRTUAL_TIME, f"--screenshot={png.resolve()}"], timeout_s)


def run_test_hook_real_time(page: Path, actions: list[str], timeout_s: float = 300.0
                            ) -> dict[str, Any]:
    """As :func:`run_test_hook`, in real time (for timings), over the DevTools protocol.

    ``--dump-dom`` in real time dumps before a large page has decoded its data, so this drives
    Chromium through ``--remote-debugging-pipe`` (fds 3 and 4, NUL-terminated JSON) and waits
    for the page's report.
    """
    import os
    import time

    to_child_r, to_child_w = os.pipe()
    from_child_r, from_child_w = os.pipe()

    def wire() -> None:  # in the child: fd 3 reads commands, fd 4 writes replies
        # Through fresh copies: a pipe end may already be fd 3 or 4, and os.pipe's ends are
        # close-on-exec, which dup2 onto itself would keep.
        read_end, write_end = os.dup(to_child_r), os.dup(from_child_w)
        os.dup2(read_end, 3)
        os.dup2(write_end, 4)

    # Chromium's helper processes may still write the profile when the browser is killed.
    with tempfile.TemporaryDirectory(prefix="sttrack-chromium-", ignore_cleanup_errors=True
                                     ) as profile:
        proc = subprocess.Popen(
            [_BINARY if Path(_BINARY).exists() else CHROMIUM, *FLAGS, f"--user-data-dir={profile}",
             "--remote-debugging-pipe",
             "about:blank"], close_fds=False, preexec_fn=wire,  # close_fds would close 3 and 4
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child_r)
        os.close(from_child_w)
        buffer = b""
        ids = iter(range(1, 1_000_000))

        def call(method: str, params: dict[str, Any], session: str | None = None) -> Any:
            nonlocal buffer
            msg_id = next(ids)
            msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params}
            if session:
                msg["sessionId"] = session
            os.write(to_child_w, json.dumps(msg).encode() + b"\0")
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                while b"\0" in buffer:
                    raw, buffer = buffer.split(b"\0", 1)
                    reply = json.loads(raw)
                    if reply.get("id") == msg_id:
                        if "error" in reply:
                            raise RuntimeError(f"{method}: {reply['error']}")
                        return reply["result"]
                chunk = os.read(from_child_r, 1 << 16)
                if not chunk:
                    raise RuntimeError("chromium closed the pipe")
                buffer += chunk
            raise TimeoutError(method)

        try:
            url = f"{page.resolve().as_uri()}?test={','.join(actions)}"
            target = call("Target.createTarget", {"url": url})["targetId"]
            session = call("Target.attachToTarget", {"targetId": target, "flatten": True}
                           )["sessionId"]
            wait = ("new Promise(r => { const t = setInterval(() => { const e = "
                    "document.getElementById('sttrack-test'); if (e && e.textContent) "
                    "{ clearInterval(t); r(e.textContent); } }, 50); })")
            for _ in range(100):  # the first contexts may be destroyed by the page's navigation
                try:
                    result = call("Runtime.evaluate", {"expression": wait, "awaitPromise": True,
                                                       "returnByValue": True}, session)
                except RuntimeError as exc:
                    if "context" not in str(exc):
                        raise
                    time.sleep(0.1)
                    continue
                value = result.get("result", {}).get("value")
                if value:
                    return dict(json.loads(value))
                time.sleep(0.1)
            raise RuntimeError("the page wrote no test report")
        finally:
            os.close(to_child_w)
            os.close(from_child_r)
            proc.kill()
            proc.wait()
