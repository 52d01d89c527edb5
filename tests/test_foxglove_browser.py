"""The live Foxglove stream in a real headless Chromium: three fed vehicles -> Zenoh -> ground
station -> foxglove-sdk WebSocket server -> the minimal protocol client page
(``offboard/app/ground/foxglove_page.html``), which subscribes, decodes and draws the scene,
plots and event log. ``OFFBOARD_SCREENSHOT=FILE`` keeps its screenshot (the docs' figure)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from offboard.app.ground.foxglove_live import serve_station
from offboard.app.ground.station import GroundStation
from offboard.io.telemetry import Event, Message
from offboard.io.zenoh_link import ground_link
from tests.test_ground_browser import CHROMIUM, DRIVER, chrome, wait_for

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "offboard" / "app" / "ground" / "foxglove_page.html"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        CHROMIUM is None or DRIVER is None, reason="needs chromium and chromedriver"
    ),
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_browser_client_draws_the_live_foxglove_stream(tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    feeder = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "ground", "feed", "--vehicles", "3",
         "--listen", ep, "--duration", "90"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )
    station = GroundStation(ground_link(ep), "all")
    live = serve_station(station, 0)
    assert live is not None
    station.start()
    driver = None
    try:
        assert wait_for(lambda: len(station.vehicles) == 3, 30.0)
        driver = chrome(tempfile.mkdtemp(prefix="chromium-", dir=tmp_path))
        driver.get(f"{PAGE.as_uri()}?ws={live.url}")

        def seen() -> dict[str, int]:
            try:
                return dict(json.loads(driver.title).get("counts", {}))
            except ValueError:
                return {}

        assert wait_for(lambda: all(seen().get(f"/offboard/uav{i}/state", 0) > 50
                                    for i in (1, 2, 3)), 30.0), seen()
        # the feeder says its events before the page connects: a few, as a service says them
        events = [
            ("uav1", "mocap", "listening for offboard.mocap/1 fixes on mocap/uav1", "info"),
            ("uav2", "mission", "start circle", "info"),
            ("uav3", "mocap-drop", "old fix on mocap/uav3 dropped: 230 ms old (max 200) "
             "(1 so far)", "warning"),
            ("uav3", "safety-hold", "vision stale for 0.32 s", "warning"),
        ]
        for k, (vid, name, detail, level) in enumerate(events):
            station.ingest_message(
                Message(vid, "events", 100 + k, time.time_ns(),
                        Event(0.0, name, detail, level))  # type: ignore[arg-type]
            )
        assert wait_for(lambda: seen().get("/offboard/uav1/scene", 0) > 5, 20.0)
        assert wait_for(lambda: "safety-hold" in driver.find_element("id", "log").text, 20.0)
        time.sleep(8.0)  # let the plots fill their 10 s window
        n = seen()
        for i in (1, 2, 3):
            for name in ("state", "setpoint", "observer", "error", "scene"):
                assert n.get(f"/offboard/uav{i}/{name}", 0) > 0, (i, name, n)
        assert "foxglove" in driver.find_element("id", "hdr").text.lower()
        shot = os.environ.get("OFFBOARD_SCREENSHOT")
        png = Path(shot) if shot else tmp_path / "foxglove.png"
        driver.save_screenshot(str(png))
        assert png.stat().st_size > 20_000
    finally:
        if driver is not None:
            driver.quit()
        station.close()
        live.close()
        feeder.terminate()
        feeder.wait(timeout=10)
