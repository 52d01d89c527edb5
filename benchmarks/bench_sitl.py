"""Simulated PX4 vehicle (issue 5): real-time factor of ``offboard sitl --speed 10`` while flying
(inner loop 250 Hz, plant 1 kHz, camera off), the fastest it can go, set-point latency to
ATTITUDE_TARGET, the inner loop's step responses against the measured PX4 v1.16.0 SIH figures,
and an offboard attitude hover's drift."""

from __future__ import annotations

import contextlib
import math
import os
import resource
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

from offboard.core import frames, model
from offboard.io.px4 import MavCmd, MavResult, Px4Mode
from offboard.sim.vehicle import VehicleConfig, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig
from offboard.sim.vehicle.response import attitude_step, thrust_step
from tests.support.pilot import PymavlinkPilot

CMD = "python -m benchmarks sitl"
INSTANCE = 39


def _flying_speed(speed: float, wall_s: float = 10.0) -> float:
    """Achieved simulated/wall time ratio of the CLI vehicle, airborne in AUTO.LOITER, with all
    its default streams on. The client only reads ATTITUDE.time_boot_ms off the raw datagrams
    (no full parse), so the figure is the vehicle's, not the client's."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", str(INSTANCE),
         "--gcs-port", "0", "--no-persist", "--speed", str(speed),
         "--param", "MIS_TAKEOFF_ALT=1.0"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    port = 14540 + INSTANCE
    pilot = PymavlinkPilot(port)
    try:
        if pilot.wait_heartbeat(10.0) is None:
            return math.nan
        pilot.takeoff()
        pilot.arm()
        pilot.wait(lambda: pilot.mode == "AUTO.LOITER", 10.0)
        ok = pilot.armed
        pilot.close()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        sock.settimeout(1.0)

        def boot_ms() -> int:
            while True:
                data = sock.recv(2048)
                # MAVLink 2 frame, msg id 30 (ATTITUDE): payload starts with time_boot_ms
                if len(data) > 14 and data[0] == 0xFD and data[7:10] == b"\x1e\x00\x00":
                    return int(struct.unpack_from("<I", data, 10)[0])

        m0, w0 = boot_ms(), time.monotonic()
        m1 = m0
        while time.monotonic() - w0 < wall_s:
            m1 = boot_ms()
        w1 = time.monotonic()
        sock.close()
        return (m1 - m0) * 1e-3 / (w1 - w0) if ok else math.nan
    finally:
        pilot.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)


def _cpu_capacity(sim_s: float = 30.0) -> float:
    """Simulated seconds per CPU second of the CLI vehicle flying (take-off to 1 m, hold) with
    its default streams, unpaced: what one free core sustains, whatever the machine's load."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", str(INSTANCE),
         "--gcs-port", "0", "--no-persist", "--speed", "1000", "--takeoff", "1.0",
         "--duration", str(sim_s)],
        check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return sim_s / cpu


def _setpoint_latency_ms(n: int = 100) -> tuple[float, float]:
    """Median and 95th percentile (ms) from SET_ATTITUDE_TARGET to ATTITUDE_TARGET showing it."""
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=INSTANCE - 1, gcs_port=0))
    pilot = PymavlinkPilot(14540 + INSTANCE - 1)
    lat: list[float] = []
    try:
        pilot.wait_heartbeat(5.0)
        pilot.command(MavCmd.SET_MESSAGE_INTERVAL, 83, 4000)  # ATTITUDE_TARGET at 250 Hz
        q = (1.0, 0.0, 0.0, 0.0)
        # PX4 refuses OFFBOARD (and arming in it) until set-points have streamed for about a
        # second; the vehicle only shows a set-point it applies, so stream first, then arm.
        t_end = time.perf_counter() + 1.5
        while time.perf_counter() < t_end:
            pilot.attitude_setpoint(q, 0.3)
            pilot.pump()
            time.sleep(0.02)
        pilot.set_mode(Px4Mode.OFFBOARD)
        pilot.command(MavCmd.COMPONENT_ARM_DISARM, 1.0, 21196.0)  # forced: bench only
        for i in range(n):
            thrust = 0.30 + 0.001 * (i % 50)
            pilot.attitude_setpoint(q, thrust)
            t0 = time.perf_counter()

            def shown(th: float = thrust) -> bool:
                m = pilot.latest.get("ATTITUDE_TARGET")
                return m is not None and abs(m.thrust - th) < 1e-4

            if pilot.wait(shown, 0.5, dt=0.0005):
                lat.append((time.perf_counter() - t0) * 1e3)
            time.sleep(0.02)
    finally:
        pilot.close()
        h.stop()
    lat.sort()
    if not lat:
        return math.nan, math.nan
    return lat[len(lat) // 2], lat[int(0.95 * (len(lat) - 1))]


@contextlib.contextmanager
def _loitering(offset: int) -> Iterator[tuple[Any, PymavlinkPilot]]:
    """A lockstep vehicle (instance INSTANCE - offset) taken off to 1 m and in AUTO.LOITER, and
    the pilot flying it."""
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=INSTANCE - offset, gcs_port=0),
                      lockstep=True)
    v = h.vehicle
    p = PymavlinkPilot(14540 + INSTANCE - offset, advance=h.advance, clock=lambda: v.t)
    try:
        p.wait_heartbeat(2.0)
        v.params.set("MIS_TAKEOFF_ALT", 1.0, persist=False)
        p.takeoff()
        p.arm()
        p.wait(lambda: p.mode == "AUTO.LOITER", 10.0)
        yield v, p
    finally:
        p.close()
        h.stop()


def _hover_drift_m(seconds: float = 10.0) -> float:
    """Lockstep: take off to 1 m, then a PD position loop on LOCAL_POSITION_NED sending attitude
    + normalised thrust at 50 Hz for ``seconds``; max 3-D distance from the start point."""
    with _loitering(2) as (v, p):
        p.wait(lambda: False, 1.0)
        ref = p.latest["LOCAL_POSITION_NED"]
        g, m = v.vp.gravity_m_s2, v.vp.mass_kg

        def send() -> None:
            lp = p.latest["LOCAL_POSITION_NED"]
            a_n = -1.2 * (lp.x - ref.x) - 1.8 * lp.vx
            a_e = -1.2 * (lp.y - ref.y) - 1.8 * lp.vy
            a_up = 2.0 * (lp.z - ref.z) + 2.5 * lp.vz
            pitch, roll = -math.atan2(a_n, g), math.atan2(a_e, g)
            u1 = m * (g + a_up) / (math.cos(roll) * math.cos(pitch))
            p.attitude_setpoint(frames.quat_from_euler((roll, pitch, 0.0)),
                                model.thrust_norm_from_force(v.vp, u1))

        for _ in range(25):
            send()
            p.step(0.02)
        assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        drift = 0.0
        for _ in range(int(seconds * 50)):
            send()
            p.step(0.02)
            lp = p.latest["LOCAL_POSITION_NED"]
            drift = max(drift, math.dist((lp.x, lp.y, lp.z), (ref.x, ref.y, ref.z)))
        return drift


def _failsafe_delay_s() -> float:
    """Lockstep: last attitude set-point (stream at 50 Hz, in OFFBOARD) -> failsafe STATUSTEXT."""
    with _loitering(3) as (v, p):
        hover = model.thrust_norm_from_force(v.vp, v.vp.hover_thrust_n)
        for i in range(100):
            if i == 50:
                p.set_mode(Px4Mode.OFFBOARD)
            p.attitude_setpoint((1.0, 0.0, 0.0, 0.0), hover)
            p.step(0.02)
        t_last = v.t - 0.02
        p.wait(lambda: any("Failsafe" in t for t in p.texts), 5.0, dt=0.004)
        t_failsafe: float = v.t - t_last
        return t_failsafe


def run() -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    rows.append({"name": "offboard sitl --speed 10, flying: real-time factor",
                 "value": _flying_speed(10.0), "unit": "x", "budget": ">= 8x",
                 "command": CMD})
    rows.append({"name": "offboard sitl --speed 100, flying: real-time factor (the ceiling)",
                 "value": _flying_speed(100.0, 5.0), "unit": "x", "budget": "-",
                 "command": CMD})
    rows.append({"name": "flying, unpaced: simulated s per CPU s (includes process start)",
                 "value": _cpu_capacity(), "unit": "x", "budget": "-", "command": CMD})
    rows.append({"name": "machine load average (1 min) during the speed rows",
                 "value": os.getloadavg()[0], "unit": "", "budget": "-", "command": CMD})
    med, p95 = _setpoint_latency_ms()
    rows.append({"name": "SET_ATTITUDE_TARGET -> ATTITUDE_TARGET latency, median",
                 "value": med, "unit": "ms", "budget": "PX4 SITL: 1-4 ms", "command": CMD})
    rows.append({"name": "SET_ATTITUDE_TARGET -> ATTITUDE_TARGET latency, p95",
                 "value": p95, "unit": "ms", "budget": "-", "command": CMD})
    cfg = VehicleConfig()
    roll = attitude_step(cfg, 0, 10.0)
    rows += [
        {"name": "roll +10 deg: dead time (2 %)", "value": roll["dead_s"] * 1e3, "unit": "ms",
         "budget": "PX4 SIH: about 50 ms", "command": CMD},
        {"name": "roll +10 deg: 10-90 % rise", "value": roll["rise_s"] * 1e3, "unit": "ms",
         "budget": "PX4 SIH: 165-180 ms", "command": CMD},
        {"name": "roll +10 deg: overshoot", "value": roll["overshoot"] * 100, "unit": "%",
         "budget": "PX4 SIH: about 10 %", "command": CMD},
        {"name": "roll +10 deg: settling (5 %)", "value": roll["settle_s"], "unit": "s",
         "budget": "PX4 SIH: 0.7-1.6 s", "command": CMD},
    ]
    pitch = attitude_step(cfg, 1, 10.0)
    rows.append({"name": "pitch +10 deg: 10-90 % rise", "value": pitch["rise_s"] * 1e3,
                 "unit": "ms", "budget": "PX4 SIH: 165-180 ms", "command": CMD})
    yaw = attitude_step(cfg, 2, 30.0, 3.0)
    rows += [
        {"name": "yaw +30 deg: dead time (2 %)", "value": yaw["dead_s"] * 1e3, "unit": "ms",
         "budget": "PX4 SIH: 170 ms", "command": CMD},
        {"name": "yaw +30 deg: 10-90 % rise", "value": yaw["rise_s"], "unit": "s",
         "budget": "PX4 SIH: 0.5 s", "command": CMD},
        {"name": "yaw +30 deg: overshoot", "value": yaw["overshoot"] * 100, "unit": "%",
         "budget": "PX4 SIH: 27 %", "command": CMD},
    ]
    rows.append({"name": "thrust step: time constant", "value": thrust_step(cfg)["tau_s"] * 1e3,
                 "unit": "ms", "budget": "PX4 SIH: 75-80 ms", "command": CMD})
    rows.append({"name": "stream stop -> PX4 failsafe (STATUSTEXT), after the last set-point",
                 "value": _failsafe_delay_s(), "unit": "s",
                 "budget": "COM_OF_LOSS_T (1.0) + 1 s; PX4 SITL: about 1-2 s", "command": CMD})
    rows.append({"name": "offboard attitude hover 10 s (PD client, 50 Hz): max drift",
                 "value": _hover_drift_m() * 100, "unit": "cm", "budget": "<= 5 cm",
                 "command": CMD})
    return rows


if __name__ == "__main__":
    for r in run():
        print(f"{r['name']}: {r['value']:.4g} {r['unit']} (budget {r['budget']})")
