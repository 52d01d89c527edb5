"""The control loop's thread does no file I/O and no heavy statistics: the flight log goes
through a bounded queue to a writer thread (nothing lost, drops counted and written), and the
live jitter figure is a streaming histogram, finite from the first tick."""

from __future__ import annotations

import asyncio
import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest

from offboard.app.service.timing import Ticker
from offboard.core.quantiles import LogHistogram, WindowedQuantiles, quantile
from offboard.io.flightlog import QueuedFlightLog, encode, read_flight_log
from tests.waiting import wait_for


def test_the_queued_log_writes_every_record_off_the_callers_thread(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    writers: set[str] = set()
    log = QueuedFlightLog(path, {"source": "test"}, period_s=0.01)
    orig = log._w.write

    def spy(rec: object) -> None:
        writers.add(threading.current_thread().name)
        orig(rec)  # type: ignore[arg-type]

    log._w.write = spy  # type: ignore[method-assign]
    for i in range(5000):
        log.write({"type": "tick", "t": float(i), "x": math.nan if i == 7 else 1.0})
    # the writer catches up on its own, before close
    assert wait_for(lambda: log.written == 5000, 20.0)
    log.close()
    assert writers == {"flight-log"}
    _meta, recs = read_flight_log(path)
    rows = list(recs)
    assert [r["t"] for r in rows] == [float(i) for i in range(5000)]
    assert rows[7]["x"] is None and log.dropped == 0


def test_a_full_queue_drops_the_newest_and_says_so_in_the_log(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    log = QueuedFlightLog(path, {"source": "test"}, maxlen=10, period_s=3600.0)
    for i in range(25):
        log.write({"type": "tick", "t": float(i)})
    assert log.dropped == 15
    log.close()
    _meta, recs = read_flight_log(path)
    rows = list(recs)
    assert [r["t"] for r in rows if r["type"] == "tick"] == [float(i) for i in range(10)]
    ev = [r for r in rows if r["type"] == "event"]
    assert len(ev) == 1 and ev[0]["name"] == "log-dropped" and "15 records" in ev[0]["detail"]


def test_encode_matches_the_cleaned_json_of_a_record() -> None:
    rec = {"a": (1.0, math.inf), "b": {"c": [math.nan, -math.inf, 2]}, "d": "x"}
    assert json.loads(encode(rec)) == {"a": [1.0, "inf"], "b": {"c": [None, "-inf", 2]}, "d": "x"}
    assert encode({"t": 0.1}) == '{"t":0.1}'


@pytest.mark.parametrize("q", [0.5, 0.9, 0.99, 1.0])
def test_the_histogram_quantile_errs_high_by_less_than_its_bin(q: float) -> None:
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.exponential(5e-5, 4000), rng.uniform(1e-3, 2e-2, 40), [0.0, 3e-7]])
    h = LogHistogram(rel=0.05)
    for v in x:
        h.add(float(v))
    exact = float(np.quantile(x, q, method="inverted_cdf"))
    got = quantile([h], q)
    assert exact <= got <= max(exact * 1.05, 1e-6) + 1e-15


def test_the_window_forgets_old_samples() -> None:
    w = WindowedQuantiles(window=100)
    assert math.isnan(w.quantile(0.99)) and math.isnan(w.max)
    for _ in range(100):
        w.add(0.05)  # a bad spell
    for _ in range(200):
        w.add(1e-5)
    assert w.quantile(0.99) < 2e-5 and w.max < 2e-5


def test_the_ticker_reports_a_finite_live_jitter_from_the_first_tick() -> None:
    ticker = Ticker(200.0)
    seen: list[float] = []

    async def go() -> None:
        # 76 ticks: the live figure is recomputed every 25 ticks from the first, so the last
        # read (tick 76) covers every tick the exact figures cover
        for _ in range(76):
            await ticker.wait_next()
            seen.append(ticker.recent_jitter_s()[0])

    asyncio.run(go())
    assert all(math.isfinite(v) and v >= 0.0 for v in seen)
    st = ticker.stats()
    p99, mx = ticker.recent_jitter_s()
    assert mx == pytest.approx(st.jitter_max_s)
    assert st.jitter_p99_s <= p99 * 1.0001 + 1e-6
