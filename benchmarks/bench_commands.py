"""Ground command to acknowledgement over Zenoh on loopback: the whole secured path.

A vehicle peer holding the shipped example dictionary (deploy/zenoh/users.txt.example, so
authentication and the per-user access control are on) runs a CommandServer whose handler runs
on an asyncio loop, as in the flight service; a ground peer logged in as ``ground`` sends
``hold`` commands one after the other (``CommandClient.send``) and times each from the put to
its ack: the freshness check, the id cache, Zenoh's access control and both hops included.
The first ``WARMUP`` commands are not counted.

    python -m benchmarks commands
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from pathlib import Path
from typing import Any

from offboard.app.ground.feeder import percentile
from offboard.io.commands import Command, CommandClient, CommandServer, Verdict
from offboard.io.zenoh_link import ZenohAuth, ground_link, open_session, service_link

CMD = "python -m benchmarks commands"
USERS = Path(__file__).resolve().parent.parent / "deploy" / "zenoh" / "users.txt.example"
WARMUP = 20


def round_trips(port: int = 7595, n: int = 500) -> list[float]:
    """Seconds from put to ack of ``n`` sequential commands."""
    loop = asyncio.new_event_loop()
    th = threading.Thread(target=loop.run_forever, name="service-loop", daemon=True)
    th.start()

    async def handler(_cmd: Command) -> Verdict:
        return Verdict(True, "holding")

    ep = f"tcp/127.0.0.1:{port}"
    out: list[float] = []
    try:
        with open_session(service_link(ep, ZenohAuth(dictionary_file=USERS))) as veh:
            server = CommandServer(veh, "bench", handler, loop=loop).start()
            with open_session(ground_link(ep, ZenohAuth("ground", "change-me-ground"))) as g:
                end = time.monotonic() + 15.0
                while not g.peers() and time.monotonic() < end:
                    time.sleep(0.05)
                client = CommandClient(g)
                client.prepare("bench")
                time.sleep(0.7)  # the ack subscription reaches the vehicle
                for i in range(n + WARMUP):
                    t0 = time.perf_counter()
                    ack = client.send("bench", "hold", timeout_s=2.0)
                    dt = time.perf_counter() - t0
                    if ack is None or not ack.ok:
                        raise RuntimeError(f"command {i}: {ack}")
                    if i >= WARMUP:
                        out.append(dt)
            server.close()
    finally:
        loop.call_soon_threadsafe(loop.stop)
        th.join(timeout=5.0)
        loop.close()
    return out


def _row(name: str, value: float, unit: str, budget: str | None = None) -> dict[str, Any]:
    r: dict[str, Any] = {"name": name, "value": float(value), "unit": unit, "command": CMD}
    if budget is not None:
        r["budget"] = budget
    return r


def run() -> list[dict[str, Any]]:
    rt = [x * 1e3 for x in round_trips()]
    return [
        _row(f"command -> ack over authenticated, access-controlled Zenoh, p50 ({len(rt)})",
             percentile(rt, 50), "ms"),
        _row("command -> ack, p99", percentile(rt, 99), "ms", "<= 20 ms"),
        _row("command -> ack, max", max(rt), "ms"),
        _row("1-min load average of the machine (2 cores)", os.getloadavg()[0], ""),
    ]  # fmt: skip


if __name__ == "__main__":
    for row in run():
        print(row)
