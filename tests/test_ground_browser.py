"""The web dashboard end to end in a real headless Chromium (ports 7560-7569): simulated
vehicles -> Zenoh -> ground station -> HTTP/SSE -> the page's 3-D track, charts and table."""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from offboard.app.ground.feeder import SimulatedFlight, feed
from offboard.app.ground.station import GroundStation
from offboard.app.ground.web import Dashboard
from offboard.io.telemetry_pub import TelemetryPublisher
from offboard.io.zenoh_link import ground_link, open_session, service_link
from tests.waiting import wait_for as _wait_for

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        CHROMIUM is None or DRIVER is None,
        reason="needs Debian's chromium and chromium-driver (make sysdeps installs them)",
    ),
]


def wait_for(pred: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    return _wait_for(pred, timeout_s, poll_s=0.05)  # a page needs longer than a socket


def chrome(user_dir: str):  # type: ignore[no-untyped-def]
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for a in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-dev-shm-usage",
        f"--user-data-dir={user_dir}",
        "--window-size=1400,1000",
    ):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(executable_path=str(DRIVER)), options=opts)


def test_the_dashboard_shows_live_vehicles_in_a_real_browser(tmp_path: Path) -> None:
    port = 7561
    srv = open_session(service_link(f"tcp/127.0.0.1:{port}"))
    pubs = [TelemetryPublisher(srv, vid).start() for vid in ("uav1", "uav2")]
    stop = threading.Event()
    gs = GroundStation(ground_link(f"tcp/127.0.0.1:{port}")).start()
    dash = Dashboard(gs.snapshot, port=0).start()
    threads = [
        threading.Thread(
            target=feed, args=(p, 30.0, 100.0, SimulatedFlight(phase=2.0 * i), stop), daemon=True
        )
        for i, p in enumerate(pubs)
    ]
    user_dir = tempfile.mkdtemp(prefix="chromium-", dir=tmp_path)
    driver = None
    try:
        assert wait_for(lambda: len(srv.peers()) == 1)
        time.sleep(0.3)
        for t in threads:
            t.start()
        driver = chrome(user_dir)
        driver.get(dash.url)
        js_frames = "return window.__offboard ? window.__offboard.frames : 0"
        assert wait_for(lambda: driver.execute_script(js_frames) >= 30, 20.0)
        assert driver.find_element("id", "link").text == "live"
        assert driver.find_element("id", "nveh").text == "2"
        # the table is rebuilt every frame: read it in one script call
        rows = driver.execute_script(
            "return [...document.querySelectorAll('#health tbody tr')].map(r => "
            "[r.dataset.vid, r.querySelector('td.pos-x').textContent]);"
        )
        x_gs = gs.snapshot()["vehicles"]["uav1"]["state"]["p_L"][0]
        assert [r[0] for r in rows] == ["uav1", "uav2"]
        # the page shows the position the ground station holds (within a refresh of motion)
        assert abs(float(rows[0][1]) - x_gs) < 0.1
        # the 3-D view and the charts were drawn (non-empty canvases)
        for cid in ("track", "errors", "dist"):
            painted = driver.execute_script(
                "const c = document.getElementById(arguments[0]);"
                "const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                "let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n;",
                cid,
            )
            assert painted > 500, cid
        # histories grow as data keeps coming: the page is live, not a still
        n0 = driver.execute_script(js_frames)
        assert wait_for(lambda: driver.execute_script(js_frames) > n0 + 10)
        driver.save_screenshot(str(tmp_path / "dashboard.png"))
        assert (tmp_path / "dashboard.png").stat().st_size > 10000
    finally:
        if driver is not None:
            driver.quit()
        stop.set()
        for t in threads:
            t.join(timeout=5)
        dash.close()
        gs.close()
        for p in pubs:
            p.close()
        srv.close()
