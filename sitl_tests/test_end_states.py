"""Every end state of ``offboard run`` as a real process against the simulated vehicle: a stall
(SIGSTOP / SIGCONT) mid-hover, a crash (SIGKILL) and the restart after it, a PX4 LAND that
never disarms, a refusal before arming, SIGTERM / SIGINT in every phase. Each test waits on
what the flight log or the vehicle's trace shows, with generous deadlines (a loaded machine)."""

from __future__ import annotations

import itertools
import json
import math
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from offboard.io.flightlog import read_flight_log
from sitl_tests.harness import REAL_PX4, run_config, start_run, vehicle

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(REAL_PX4 is not None, reason="needs the simulated vehicle's truth"),
]
EXIT_WITHIN_S = 5.0  # the end state to the process gone


def events(log: Path) -> list[dict[str, Any]]:
    out = []
    if not log.exists():
        return out
    for line in log.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:  # the line being written
            continue
        if r.get("type") == "event":
            out.append(r)
    return out


def wait_for(cond: Callable[[], Any], timeout_s: float, what: str) -> Any:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def event_seen(log: Path, name: str, detail: str = "") -> Callable[[], bool]:
    return lambda: any(e["name"] == name and detail in e["detail"] for e in events(log))


def finish(proc: subprocess.Popen[str], timeout_s: float = 120.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


def exits_within(proc: subprocess.Popen[str], t_end_state: float) -> tuple[int, str, str, float]:
    """The exit code, output and how long after ``t_end_state`` (monotonic) the process was
    gone (waited for with a deadline far beyond the bar, so that the figure is measured)."""
    rc, out, err = finish(proc, 60.0)
    return rc, out, err, time.monotonic() - t_end_state


def tilt_deg(rec: dict[str, Any]) -> float:
    ph, th, _ = rec["cmd"]["euler_r"]
    return math.degrees(math.acos(math.cos(ph) * math.cos(th)))


# --- stalls -----------------------------------------------------------------------------------


def stall_flight(
    tmp: Path, instance: int, stall_s: float
) -> tuple[int, str, list[dict[str, Any]], Any]:
    cfg = run_config(tmp, "hover", instance)
    log = tmp / "stall.jsonl"
    with vehicle(instance, tmp) as h:
        assert h is not None
        proc = start_run(cfg.path, log, "--no-telemetry")
        try:
            wait_for(event_seen(log, "mission", "start hover"), 120.0, "the hover")
            time.sleep(1.0)  # the stimulus: one second into the hover, then the stall
            proc.send_signal(signal.SIGSTOP)
            time.sleep(stall_s)
            proc.send_signal(signal.SIGCONT)
            rc, _out, err = finish(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
    _meta, recs = read_flight_log(log)
    return rc, err, list(recs), h


def after_the_gap(
    recs: list[dict[str, Any]], stall_s: float
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The last setpoint before the stall and every one after it (computed or re-sent)."""
    ticks = [r for r in recs if r["type"] == "tick" and "cmd" in r]
    gaps = [(b["t"] - a["t"], i) for i, (a, b) in enumerate(itertools.pairwise(ticks))]
    dt, i = max(gaps)
    assert dt > 0.5 * stall_s, f"no gap of {stall_s} s in the ticks (largest {dt:.3f} s)"
    return ticks[i], ticks[i + 1 :]


@pytest.mark.parametrize(("stall_s", "instance"), [(0.6, 70), (4.0, 71)])
def test_a_stall_mid_hover_sends_no_extreme_setpoint_and_lands(
    tmp_path: Path, stall_s: float, instance: int
) -> None:
    rc, err, recs, h = stall_flight(tmp_path, instance, stall_s)
    before, after = after_the_gap(recs, stall_s)
    worst = max((tilt_deg(r) for r in after), default=0.0)
    assert worst <= tilt_deg(before) + 10.0, (tilt_deg(before), worst)
    first = after[0] if after else None
    if first is not None:  # the first setpoint after the gap: no burst in thrust either
        assert abs(first["thrust_norm"] - before["thrust_norm"]) < 0.1, (before, first)
        assert first.get("resent") or first.get("gap"), first
    # the stall rule lands (or PX4's offboard loss, COM_OF_LOSS_T 1 s, took over first)
    assert rc == 1, err
    evs = [r for r in recs if r["type"] == "event"]
    reasons = " ".join(e["detail"] for e in evs if e["name"] in ("safety-land", "px4-mode"))
    assert "the loop stalled" in reasons or "left OFFBOARD" in reasons, reasons
    final = h.final()
    assert not final["armed"] and abs(final["p_L"][2]) < 0.05, final


# --- refusals and restarts ----------------------------------------------------------------------


def test_a_start_closer_to_the_fence_than_the_margin_is_refused_and_exits(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 72)
    log = tmp_path / "near.jsonl"
    with vehicle(72, tmp_path, extra=("--start", "0.95,0")) as h:
        assert h is not None
        proc = start_run(cfg.path, log, "--no-telemetry")
        wait_for(event_seen(log, "abort"), 120.0, "the refusal")
        rc, _out, err, after = exits_within(proc, time.monotonic())
    assert rc == 3, err
    abort = next(e for e in events(log) if e["name"] == "abort")["detail"]
    assert "closer to the fence than fence_margin_m 0.1 m" in abort and "> 0.900 m" in abort
    assert after < EXIT_WITHIN_S, f"exited {after:.1f} s after the refusal"
    assert all(not s["armed"] for s in h.trace())


def test_a_crash_mid_landing_and_the_restarts_after_it(tmp_path: Path) -> None:
    """SIGKILL while landing: PX4's offboard-loss failsafe takes the vehicle down. A restart
    finds the flight marker and refuses at once, while PX4 still flies the vehicle and after it
    has landed and disarmed. The vehicle is never armed again."""
    cfg = run_config(tmp_path, "hover", 73)
    marker = tmp_path / ".in-flight-sitl-73.json"
    with vehicle(73, tmp_path) as h:
        assert h is not None
        first = start_run(cfg.path, tmp_path / "first.jsonl", "--no-telemetry")
        try:
            wait_for(event_seen(tmp_path / "first.jsonl", "mission", "start hover"), 120.0, "hover")
            assert marker.exists()
            first.send_signal(signal.SIGTERM)  # land ...
            wait_for(event_seen(tmp_path / "first.jsonl", "landing"), 60.0, "the landing")
            first.send_signal(signal.SIGKILL)  # ... and crash while landing
            first.wait(30)
        finally:
            if first.poll() is None:
                first.kill()
        assert marker.exists()  # a crash leaves it
        # restart while PX4 still flies the vehicle (armed): refused at once
        log2 = tmp_path / "second.jsonl"
        second = start_run(cfg.path, log2, "--no-telemetry")
        wait_for(event_seen(log2, "abort"), 120.0, "the second refusal")
        rc2, _o, err2, after2 = exits_within(second, time.monotonic())
        # the vehicle comes down and disarms (PX4's failsafe); a restart then still refuses
        wait_for(lambda: h.proc.poll() is None and not armed_now(h), 120.0, "PX4 to disarm")
        log3 = tmp_path / "third.jsonl"
        third = start_run(cfg.path, log3, "--no-telemetry")
        rc3, _o, err3 = finish(third)
    assert rc2 == 3 and rc3 == 3, (err2, err3)
    for log in (log2, log3):
        abort = next(e for e in events(log) if e["name"] == "abort")["detail"]
        assert "restart after a flight that did not end cleanly" in abort and str(marker) in abort
        assert not event_seen(log, "armed")()
    assert after2 < EXIT_WITHIN_S, f"exited {after2:.1f} s after the refusal"
    t_kill = max(s["t"] for s in h.trace() if s["mode"] == "OFFBOARD")
    rearmed = [s for s in h.trace() if s["t"] > t_kill and s["mode"] == "OFFBOARD"]
    assert not rearmed and not h.final()["armed"] and abs(h.final()["p_L"][2]) < 0.05


def armed_now(h: Any) -> bool:
    recs = [r for r in h._records() if "armed" in r]
    return bool(recs and recs[-1]["armed"])


def test_a_vehicle_found_armed_is_refused_and_the_service_exits_at_once(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 74)
    # PX4's failsafe lands the vehicle after the crash; without auto-disarm it stays armed
    with vehicle(74, tmp_path, extra=("--param", "COM_DISARM_LAND=-1")) as h:
        assert h is not None
        first = start_run(cfg.path, tmp_path / "first.jsonl", "--no-telemetry")
        try:
            wait_for(event_seen(tmp_path / "first.jsonl", "mission", "start hover"), 120.0, "hover")
            first.send_signal(signal.SIGKILL)  # PX4 flies on in its failsafe, armed
            first.wait(30)
        finally:
            if first.poll() is None:
                first.kill()
        (tmp_path / ".in-flight-sitl-74.json").unlink()  # the operator's decision
        assert armed_now(h)
        log = tmp_path / "second.jsonl"
        second = start_run(cfg.path, log, "--no-telemetry")
        wait_for(event_seen(log, "abort", "already armed"), 120.0, "the refusal")
        rc, _out, err, after = exits_within(second, time.monotonic())
    assert rc == 3, err
    assert after < EXIT_WITHIN_S, f"exited {after:.1f} s after the refusal"


# --- PX4 lands but never disarms ------------------------------------------------------------------


def test_after_a_px4_land_that_never_disarms_the_service_disarms_and_exits(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 75)
    log = tmp_path / "land.jsonl"
    with vehicle(75, tmp_path, extra=("--param", "COM_DISARM_LAND=-1")) as h:
        assert h is not None
        proc = start_run(cfg.path, log, "--no-telemetry")
        try:
            wait_for(event_seen(log, "mission", "start hover"), 120.0, "the hover")
            proc.send_signal(signal.SIGTERM)  # land: handed over to PX4's AUTO.LAND
            wait_for(event_seen(log, "px4-land", "NAV_LAND accepted"), 60.0, "the hand-over")
            rc, _out, err = finish(proc, 120.0)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert rc == 0, err
    assert event_seen(log, "disarm", "PX4 landed but stayed armed")()
    assert not h.final()["armed"] and abs(h.final()["p_L"][2]) < 0.05


# --- signals in every phase ----------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_before_the_link_is_up_exits_at_once(tmp_path: Path, sig: int) -> None:
    cfg = run_config(tmp_path, "hover", 76)  # no vehicle: waiting for PX4's heartbeat
    log = tmp_path / "wait.jsonl"
    proc = start_run(cfg.path, log, "--no-telemetry", "--preflight-timeout", "600")
    wait_for(lambda: log.exists() and event_seen(log, "scheduling")(), 120.0, "the start")
    proc.send_signal(sig)
    rc, _out, err, after = exits_within(proc, time.monotonic())
    assert rc == 3, err
    assert after < EXIT_WITHIN_S, f"exited {after:.1f} s after {signal.Signals(sig).name}"


@pytest.mark.parametrize(
    ("sig", "after_event", "instance"),
    [
        (signal.SIGTERM, ("px4-params", ""), 77),  # pre-flight: checks, waiting for the fix
        (signal.SIGINT, ("preflight", "ok"), 78),  # the idle stream before OFFBOARD + arming
    ],
)
def test_a_signal_on_the_ground_exits_without_flying(
    tmp_path: Path, sig: int, after_event: tuple[str, str], instance: int
) -> None:
    cfg = run_config(tmp_path, "hover", instance)
    log = tmp_path / "ground.jsonl"
    with vehicle(instance, tmp_path) as h:
        assert h is not None
        proc = start_run(cfg.path, log, "--no-telemetry")
        wait_for(event_seen(log, *after_event), 120.0, after_event[0])
        proc.send_signal(sig)
        rc, _out, err, after = exits_within(proc, time.monotonic())
    assert rc in (0, 3), err
    assert after < EXIT_WITHIN_S, f"exited {after:.1f} s after {signal.Signals(sig).name}"
    assert not event_seen(log, "flying")()
    assert not h.final()["armed"]
    # no mode was asked of PX4 after the signal (the idle stream's 1 s wait used to end in
    # MAV_CMD_DO_SET_MODE OFFBOARD, then the refusal)
    assert not [r for r in h.requests() if r["req"] == "command" and r["what"] == 176]


def test_a_second_signal_while_px4_lands_exits_and_px4_lands(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 79)
    log = tmp_path / "twice.jsonl"
    with vehicle(79, tmp_path) as h:
        assert h is not None
        proc = start_run(cfg.path, log, "--no-telemetry")
        try:
            wait_for(event_seen(log, "mission", "start hover"), 120.0, "the hover")
            proc.send_signal(signal.SIGTERM)
            wait_for(event_seen(log, "px4-land", "NAV_LAND accepted"), 60.0, "the hand-over")
            proc.send_signal(signal.SIGINT)
            rc, _out, err, after = exits_within(proc, time.monotonic())
        finally:
            if proc.poll() is None:
                proc.kill()
        wait_for(lambda: not armed_now(h), 120.0, "PX4 to land and disarm")
    assert rc in (0, 4), err  # 4: PX4 was still landing, armed, when the service left
    assert after < EXIT_WITHIN_S, f"exited {after:.1f} s after the second signal"
    assert abs(h.final()["p_L"][2]) < 0.05


# --- the floor against an estimate that reads below zero on the ground ---------------------------


def test_an_estimate_reading_025_m_below_zero_on_the_ground_still_flies_and_lands(
    tmp_path: Path,
) -> None:
    """A real PX4's local z reads -0.18 to -0.25 m on the ground after boot: every fix the
    service gets is shifted by -0.25 m (the lab fence, floor -0.2 m). The mission flies, and
    lands on that ground."""
    from sitl_tests.harness import fly, make_service

    cfg = run_config(tmp_path, "hover", 69)
    with vehicle(69, tmp_path) as h:
        assert h is not None
        svc = make_service(cfg, tmp_path)
        inner = svc.on_fix

        def low(t: float, p: Any, t_rx: float | None = None) -> None:
            inner(t, (p[0], p[1], p[2] - 0.25), t_rx)

        svc.on_fix = low  # type: ignore[method-assign,assignment]
        res = fly(svc)
    assert res.ok and res.mission_completed and res.landed, res.reason
    assert svc.z_ground == pytest.approx(-0.25, abs=0.03)
    assert not h.final()["armed"] and abs(h.final()["p_L"][2]) < 0.05
    assert max(s["p_L"][2] for s in h.trace()) > 1.1  # 1 m above the (lower) estimated ground
