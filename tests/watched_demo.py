"""`offboard demo` as a user watches it: the demo, `offboard ground --web` on its telemetry, a
headless Chromium on the dashboard and a CPU-bound job on one core, all real processes.

``watched_demo(out_dir)`` returns the demo's JSON figures plus what the page showed: every
health-row jitter p99 the page displayed while the loop ran (read from the DOM), and the path of
a screenshot taken mid-circle. Run it inside ``/work/bin/isolated`` (fixed loopback ports).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from offboard.app.service.sched import normal_scheduling

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
REPO = Path(__file__).resolve().parents[1]
HOG = "while True:\n    pass\n"
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--window-size=1400,1000",
)


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def chrome(user_dir: str) -> Any:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for a in (*CHROMIUM_FLAGS, f"--user-data-dir={user_dir}"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(executable_path=str(DRIVER)), options=opts)


def _offboard(*args: str) -> list[str]:
    return [sys.executable, "-m", "offboard.app.cli", *args]


# The health row of the first vehicle: its jitter p99 cell, and the vehicle's mode and state.
_READ_ROW = """
const r = document.querySelector('#health tbody tr');
if (!r) return null;
const cells = [...r.querySelectorAll('td')].map(c => c.textContent);
const head = [...document.querySelectorAll('#health thead th')].map(h => h.textContent);
return {cells: cells, head: head};
"""


def _stop(p: subprocess.Popen[Any] | None, timeout_s: float = 10.0) -> None:
    if p is None or p.poll() is not None:
        return
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def watched_demo(
    out_dir: Path, hog: bool = True, browser: bool = True, shot_after_s: float = 15.0
) -> dict[str, Any]:
    """Fly ``offboard demo`` watched (see the module doc); the demo's figures plus ``page``:
    ``jitter_cells`` (mode, jitter p99 text) per read of the health row, ``read_s`` (when each
    was read, s on the monotonic clock), ``rows`` and
    ``screenshot`` (taken ``shot_after_s`` into the circle). Every process starts at normal
    scheduling, as from a user's shell, even when the caller's thread runs real-time (a test
    session in which an in-process flight raised it)."""
    with normal_scheduling():
        return _watched_demo(out_dir, hog, browser, shot_after_s)


def _watched_demo(out_dir: Path, hog: bool, browser: bool, shot_after_s: float) -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    web_port = _free_tcp_port()
    procs: list[subprocess.Popen[Any]] = []
    driver = None
    page: dict[str, Any] = {
        "jitter_cells": [],
        "read_s": [],
        "rows": 0,
        "screenshot": None,
        "slow": [],  # (what, s) of every browser call over 1 s, and the screenshot's
    }
    user_dir = tempfile.mkdtemp(prefix="chromium-", dir=out_dir)
    try:
        if hog:  # a CPU-bound job on one core, as a test run beside the demo
            procs.append(
                subprocess.Popen(["taskset", "-c", "0", sys.executable, "-c", HOG], env=env)
            )
        demo = subprocess.Popen(
            _offboard("demo", "--json", "--no-plot", "--out", str(out_dir)),
            stdout=subprocess.PIPE,
            stderr=open(out_dir / "demo.err", "w"),  # noqa: SIM115 (closed with the process)
            text=True,
            env=env,
            cwd=REPO,
        )
        procs.append(demo)
        ground = subprocess.Popen(
            _offboard(
                "ground", "--connect", "tcp/127.0.0.1:7457", "--web", str(web_port), "--no-view"
            ),
            stdout=subprocess.DEVNULL,
            stderr=open(out_dir / "ground.err", "w"),  # noqa: SIM115
            env=env,
            cwd=REPO,
        )
        procs.append(ground)
        if browser:
            driver = chrome(user_dir)
            url = f"http://127.0.0.1:{web_port}/"
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                try:
                    driver.get(url)
                    break
                except Exception:
                    time.sleep(0.5)
            shot = out_dir / "dashboard.png"
            circle = _CircleClock(out_dir / "flight.jsonl")
            while demo.poll() is None:
                t_read = time.monotonic()
                try:
                    row = driver.execute_script(_READ_ROW)
                except Exception as exc:
                    row = None
                    page["slow"].append(("read failed", type(exc).__name__))
                if time.monotonic() - t_read > 1.0:
                    page["slow"].append(("read", round(time.monotonic() - t_read, 2)))
                if row:
                    cells = dict(zip(row["head"], row["cells"], strict=False))
                    page["rows"] += 1
                    jit = cells.get("jitter p99 ms")
                    mode = cells.get("mode", "")
                    page["jitter_cells"].append((mode, jit))
                    page["read_s"].append(time.monotonic())
                    if page["screenshot"] is None and circle.seconds() >= shot_after_s:
                        t_shot = time.monotonic()
                        driver.save_screenshot(str(shot))
                        page["screenshot"] = str(shot)
                        page["slow"].append(("screenshot", round(time.monotonic() - t_shot, 2)))
                time.sleep(0.5)
        out, _ = demo.communicate(timeout=600)
        res: dict[str, Any] = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    finally:
        if driver is not None:
            with contextlib.suppress(Exception):
                driver.quit()
        for p in reversed(procs):
            _stop(p)
    res["page"] = page
    return res


class _CircleClock:
    """Wall seconds since the flight log first showed a scored (circle) tick."""

    def __init__(self, log: Path) -> None:
        self.log = log
        self.t0 = math.nan

    def seconds(self) -> float:
        if math.isnan(self.t0) and _scored_tick_in_tail(self.log):
            self.t0 = time.monotonic()
        return time.monotonic() - self.t0 if not math.isnan(self.t0) else -math.inf


def _scored_tick_in_tail(log: Path) -> bool:
    try:
        with log.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(f.tell() - 20000, 0))
            tail = f.read().decode("utf-8", "replace").splitlines()[1:]
    except OSError:
        return False
    for line in reversed(tail):
        try:
            r = json.loads(line)
        except ValueError:
            continue
        if r.get("type") == "tick" and r.get("ctl"):
            return bool(r.get("scored"))
    return False
