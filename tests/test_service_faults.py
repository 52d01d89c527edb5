"""Faults of the flight service without a vehicle: a mission outside the fence refused at load
(a real ``offboard run`` process, nothing opened), the floor judged from the ground the vehicle
stood on, the restart marker, and a control step after a gap (nothing integrated across it)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.app.service.control import ControlCore
from offboard.app.service.restart import FlightMarker
from offboard.config.mission import load_mission
from offboard.config.vehicle import load_vehicle
from offboard.core.gains import Gains
from offboard.core.mission import (
    Mission,
    Segment,
    fence_violation,
    mission_fence_error,
    plan,
)
from offboard.core.safety import SafetyInputs, SafetyLimits, SafetySupervisor, inside_geofence
from offboard.core.trajectory import Ch3Circle, Hover
from offboard.core.types import State, TrajectoryPoint

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "mission_configs" / "missions"
LAB = SafetyLimits()  # +-1 m walls, 2.5 m ceiling, floor 0.2 m below the ground, margin 0.1 m


def mission_file(tmp: Path, name: str, trajectory: str, extra: str = "") -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(
        f"schema: offboard.mission/1\nname: {name}\n{extra}segments:\n"
        f"  - name: {name}\n    trajectory: {trajectory}\n"
    )
    return p


def run_config(tmp: Path, mission: Path) -> Path:
    p = tmp / "run.yaml"
    p.write_text(
        f"schema: offboard.service/1\nmission: {mission}\n"
        "link: {url: 'udpin://127.0.0.1:14597'}\ntelemetry: {enabled: false}\n"
        f"log: {{dir: {tmp}}}\n"
    )
    return p


def offboard_run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "run", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


# --- a mission outside the fence ------------------------------------------------------------


def test_a_hover_outside_the_fence_is_refused_at_load_naming_the_segment_and_the_point(
    tmp_path: Path,
) -> None:
    far = mission_file(tmp_path, "far", "{type: hover, p: [5.0, 0.0, 1.0], duration_s: 5}")
    r = offboard_run("--config", str(run_config(tmp_path, far)), "--no-telemetry")
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    # the transfer to it leaves first; the segment is named when flown from there
    assert "to far at" in line and "(transfer)" in line and "x = 0.9" in line, line
    assert "> 0.900 m" in line and r.stdout == ""
    assert not (tmp_path / ".in-flight-s500-1.json").exists()


def test_a_mission_given_with_dash_dash_mission_is_checked_too(tmp_path: Path) -> None:
    ok = run_config(tmp_path, MISSIONS / "hover.yaml")
    high = mission_file(tmp_path, "high", "{type: hover, p: [0.0, 0.0, 2.45], duration_s: 5}")
    r = offboard_run("--config", str(ok), "--mission", str(high), "--no-telemetry")
    assert r.returncode == 2, r.stderr
    assert str(high) in r.stderr and "z = 2.4" in r.stderr and "> 2.400 m" in r.stderr


def test_every_phase_is_checked_a_circle_leaving_the_fence_halfway_is_named() -> None:
    # the chapter-3 circle (radius 0.5 m) moved 0.6 m along -x: start and end inside, the far
    # side at x = -1.1 m outside
    from offboard.core.mission import Shifted

    circle = Shifted(Ch3Circle(), (-0.6, 0.0, 0.0))
    m = Mission("c", (Segment("circle", circle, duration_s=40.0),), takeoff_altitude_m=1.0)
    out = fence_violation(plan(m, (0.0, 0.0, 0.0)), LAB, 0.0, LAB.fence_margin_m)
    assert out is not None and out.startswith("circle at ") and "(segment)" in out, out
    t = float(out.split(" at ")[1].split(" s")[0])
    assert 5.0 < t < 35.0 and "x = -0.9" in out and "< -0.900 m" in out, out
    # a take-off climbing through the ceiling: the take-off is named
    tall = Mission("t", (Segment("h", Hover((0.0, 0.0, 2.45), duration_s=1.0)),), 2.45)
    out = fence_violation(plan(tall, (0.0, 0.0, 0.0)), LAB, 0.0, LAB.fence_margin_m)
    assert out is not None and out.startswith("takeoff at ") and "z = 2.4" in out, out


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_mission_fits_the_lab_fence_with_its_margin(path: Path) -> None:
    assert mission_fence_error(load_mission(path), LAB) is None


# --- the floor against a real estimator -------------------------------------------------------


def inputs(z: float, z_ground: float) -> SafetyInputs:
    return SafetyInputs(
        t=1.0, state=State(p_L=(0.0, 0.0, z)), estimate_age_s=0.0, z_ground=z_ground
    )


def test_the_floor_is_judged_from_the_ground_the_vehicle_stood_on() -> None:
    # a real PX4's estimate reads -0.25 m on the ground: the vehicle flies
    sup = SafetySupervisor(LAB)
    assert sup.assess(inputs(-0.26, z_ground=-0.25)).action.name == "OK"
    assert inside_geofence((0.0, 0.0, -0.44), LAB, z_ground=-0.25)
    # a genuine breach, 0.2 m below where it stood, still lands
    v = sup.assess(inputs(-0.46, z_ground=-0.25))
    assert v.action.name == "LAND" and "z = -0.460 m < -0.450 m" in v.reasons[0], v.reasons
    # judged from z = 0 the same ground reading was a breach
    assert SafetySupervisor(LAB).assess(inputs(-0.26, z_ground=0.0)).action.name == "LAND"


def test_a_mission_planned_from_a_low_ground_lands_on_that_ground() -> None:
    m = load_mission(MISSIONS / "hover.yaml")
    phases = plan(m, (0.0, 0.0, -0.25))
    end = phases[-1].trajectory.at(phases[-1].duration_s).p
    assert phases[-1].kind == "landing" and end[2] == pytest.approx(-0.25)
    assert fence_violation(phases, LAB, z_ground=-0.25) is None


# --- restarts ---------------------------------------------------------------------------------


def test_the_restart_marker_names_the_flight_it_found(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mk = FlightMarker(tmp_path, "uav1")
    assert mk.found() is None
    mk.write(tmp_path / "f.jsonl")
    monkeypatch.setenv("NRESTARTS", "2")
    why = FlightMarker(tmp_path, "uav1").found()
    assert why is not None and f"pid {os.getpid()}" in why and "f.jsonl" in why
    assert "systemd restart 2" in why and str(mk.path) in why
    assert FlightMarker(tmp_path, "uav2").found() is None  # one marker per vehicle
    mk.clear()
    assert not mk.path.exists() and FlightMarker(tmp_path, "uav1").found() is None


# --- a gap in the control steps ------------------------------------------------------------------


def test_a_step_after_a_gap_integrates_nothing_across_it() -> None:
    vp = load_vehicle("s500")
    ref = TrajectoryPoint(p=(0.0, 0.0, 1.0))
    hover = State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    # after the gap the vehicle drifted: 0.2 m off at 0.3 m/s (PX4 flew the last setpoint)
    after = State((0.2, 0.0, 1.0), (0.3, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def core_after_hover() -> ControlCore:
        c = ControlCore(vp, "bsmc", "ndo", Gains(), LAB)
        c.reset()
        for k in range(300):
            c.step(k * 0.01, 0.01, hover, ref)
        return c

    def tilt(out: object) -> float:
        ph, th, _ = out.limited.cmd.euler_r  # type: ignore[attr-defined]
        return math.degrees(math.acos(math.cos(ph) * math.cos(th)))

    before = core_after_hover()
    last = before.step(3.0, 0.01, hover, ref)
    d_before = before.last_d_hat
    resumed = before.step(7.0, 0.01, after, ref, gap=True)
    # the disturbance estimate goes on from where it was: no kick from the jump in velocity
    assert math.dist(resumed.d_hat_p, d_before) < 0.5, (resumed.d_hat_p, d_before)
    # a step across the whole gap (the observer advanced 4 s at once) is what the gap avoids
    naive = core_after_hover().step(7.0, 4.0, after, ref)
    assert math.dist(naive.d_hat_p, d_before) > 3.0, naive.d_hat_p
    assert tilt(resumed) < tilt(last) + 10.0 < tilt(naive)


def test_a_disabled_flight_marker_never_finds_a_restart(tmp_path: Path) -> None:
    """offboard demo flies a freshly started simulated vehicle each time: a demo killed in
    flight must not make the next demo refuse as a restart (the marker is off there)."""
    from offboard.app.service.restart import FlightMarker

    on = FlightMarker(tmp_path, "s500-demo")
    on.write(tmp_path / "flight.jsonl")
    assert on.found() is not None  # an unfinished flight is a restart for the real service
    off = FlightMarker(tmp_path, "s500-demo", enabled=False)
    assert off.found() is None
    off.write(None)
    off.clear()
    assert on.path.exists()  # the disabled marker neither wrote nor removed anything
