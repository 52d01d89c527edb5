"""Mission sequencing (offboard.core.mission) and the mission/run config files."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

import pytest

from offboard.config.errors import ConfigError
from offboard.config.mission import load_mission
from offboard.config.service import load_service_config
from offboard.core.mission import DIVERGENCE_S, Mission, MissionRunner, MissionStep, Segment, plan
from offboard.core.trajectory import Ch5Path, Hover, Line

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = sorted((ROOT / "mission_configs" / "missions").glob("*.yaml"))
FLIGHTS = sorted((ROOT / "mission_configs" / "flight").glob("*.yaml"))


def simple() -> Mission:
    return Mission(
        "t",
        (Segment("hover", Hover((0.5, 0.0, 1.0), duration_s=2.0)),),
        takeoff_altitude_m=1.0,
        takeoff_s=2.0,
        landing_s=2.0,
        min_transfer_s=1.0,
    )


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_every_mission_file_loads_and_plans_from_the_origin(path: Path) -> None:
    phases = plan(load_mission(path), (0.0, 0.0, 0.0))
    assert phases[-1].kind == "landing"
    for a, b in itertools.pairwise(phases):  # phases meet end to start
        assert math.dist(a.trajectory.at(a.duration_s).p, b.trajectory.at(0.0).p) < 1e-3


@pytest.mark.parametrize("path", FLIGHTS, ids=lambda p: p.name)
def test_every_run_config_loads(path: Path) -> None:
    cfg = load_service_config(path)
    assert 50.0 <= cfg.rate_hz <= 250.0


def test_plan_inserts_a_transfer_where_a_segment_starts_elsewhere() -> None:
    phases = plan(simple(), (0.0, 0.0, 0.0))
    assert [p.kind for p in phases] == ["takeoff", "transfer", "segment", "landing"]
    assert phases[1].trajectory.at(0.0).p == (0.0, 0.0, 1.0)
    assert phases[1].trajectory.at(phases[1].duration_s).p == pytest.approx((0.5, 0.0, 1.0))
    assert phases[-1].trajectory.at(phases[-1].duration_s).p == pytest.approx((0.5, 0.0, 0.0))


def fly(runner: MissionRunner, dt: float, n: int, offset: float = 0.0) -> list[str]:
    events: list[str] = []
    for _ in range(n):
        p = runner.phase.trajectory.at(min(runner.t_phase + dt, runner.phase.duration_s)).p
        step = runner.step(dt, (p[0] + offset, p[1], p[2]))
        if step.event:
            events.append(step.event)
        if step.done or step.abort:
            break
    return events


def test_a_perfectly_tracked_mission_runs_every_phase_then_is_done() -> None:
    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    events = fly(runner, 0.01, 10_000)
    assert runner.finished and runner.aborted is None
    assert events[0] == "start takeoff" and events[-1] == "landing flown"
    assert "hover done; start landing" in events


def fly_with_error(runner: MissionRunner, dt: float, err_at: Any) -> MissionStep | None:
    """Step ``runner`` with the vehicle ``err_at(t)`` m off its reference along x, until an
    abort (returned) or the end of the mission (None)."""
    t = 0.0
    for _ in range(100_000):
        p = runner.phase.trajectory.at(min(runner.t_phase + dt, runner.phase.duration_s)).p
        t += dt
        step = runner.step(dt, (p[0] + err_at(t), p[1], p[2]))
        if step.abort:
            return step
        if step.done:
            return None
    raise AssertionError("the mission never ended")


def test_a_diverging_tracking_error_aborts_naming_the_phase() -> None:
    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    step = fly_with_error(runner, 0.01, lambda t: 0.3 * t)  # runs away at 0.3 m/s
    assert step is not None and step.abort is not None
    assert step.abort.startswith("takeoff: tracking error diverging"), step.abort
    # above the 0.5 m tolerance from t = 1.67 s; judged diverging one second later, at 0.8 m
    assert f"over {DIVERGENCE_S:.1f} s" in step.abort and "-> 0.80" in step.abort, step.abort


def test_a_gust_throwing_the_vehicle_far_off_and_recovering_does_not_abort() -> None:
    # at the gust's onset 0.9 m off (the phase's tolerance is 0.5 m), back within 0.8 s
    def gust(t: float) -> float:
        return 0.9 * math.exp(-(((t - 1.5) / 0.4) ** 2))

    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    assert fly_with_error(runner, 0.01, gust) is None
    assert runner.finished and runner.aborted is None


def test_a_vehicle_lagging_its_climbing_reference_is_no_divergence() -> None:
    # a slow machine: the vehicle lags the take-off ramp, the error grows past the tolerance
    # for more than a second, but the vehicle climbs towards its reference all the while
    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    runner.step(0.01, (0.0, 0.0, 0.0))
    for i in range(1, 200):
        ref = runner.phase.trajectory.at(min(runner.t_phase + 0.01, 2.0)).p
        lag = 0.51 + 0.2 * i / 200  # 0.51 -> 0.71 m below the reference over the 2 s ramp
        s = runner.step(0.01, (0.0, 0.0, ref[2] - lag), v_L=(0.0, 0.0, 0.3))
        assert s.abort is None, s.abort
    # the same error, the vehicle not climbing (stuck, or blown away): diverging
    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    runner.step(0.01, (0.0, 0.0, 0.0))
    for i in range(1, 200):
        ref = runner.phase.trajectory.at(min(runner.t_phase + 0.01, 2.0)).p
        s = runner.step(0.01, (0.0, 0.0, ref[2] - 0.51 - 0.2 * i / 200), v_L=(0.0, 0.0, -0.05))
        if s.abort:
            break
    assert s.abort is not None and "diverging" in s.abort


def _to_the_landing(runner: MissionRunner) -> None:
    """Fly ``runner`` on its reference until its landing phase begins."""
    while runner.phase.kind != "landing":
        ref = runner.phase.trajectory.at(min(runner.t_phase + 0.01, runner.phase.duration_s))
        runner.step(0.01, ref.p, v_L=(0.0, 0.0, 0.0))


def test_the_land_detector_ends_a_landing_that_a_drifting_estimate_never_reaches() -> None:
    # PX4's height estimate drifts up while the vehicle stands on the ground (SIH's EKF2 read
    # up to 1 m high): from touchdown the estimate stops at 0.45 m and climbs 0.3 m/s while
    # the reference goes on down to the ground
    mission = dataclasses.replace(simple(), landing_s=6.0)

    def land(detector_after_s: float) -> MissionStep:
        runner = MissionRunner(plan(mission, (0.0, 0.0, 0.0)))
        _to_the_landing(runner)
        t_touch = math.nan
        while True:
            ref = runner.phase.trajectory.at(min(runner.t_phase + 0.01, 6.0)).p
            if math.isnan(t_touch) and ref[2] < 0.45:
                t_touch = runner.t_phase
            since = runner.t_phase - t_touch if not math.isnan(t_touch) else -1.0
            z = max(ref[2], 0.45) + 0.3 * max(since, 0.0)
            s = runner.step(0.01, (ref[0], ref[1], z), v_L=(0.0, 0.0, 0.0),
                            on_ground=since >= detector_after_s)
            if s.done or s.abort:
                return s

    drifting = land(math.inf)  # no land detector: the error grows, the landing aborts
    assert drifting.abort is not None and "landing: tracking error diverging" in drifting.abort
    s = land(0.5)  # the land detector fires 0.5 s after touchdown
    assert s.done and s.abort is None and s.event == "landing flown: on the ground"


def test_the_land_detector_does_not_end_a_phase_before_the_landing() -> None:
    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    s = runner.step(0.01, (0.0, 0.0, 0.0), on_ground=True)  # the take-off starts on the ground
    assert not s.done and s.phase == "takeoff"


def test_a_steady_error_above_the_tolerance_is_no_divergence() -> None:
    runner = MissionRunner(plan(simple(), (0.0, 0.0, 0.0)))
    step = fly_with_error(runner, 0.01, lambda t: 0.6)
    # 0.6 m off all the way, not growing: the take-off ends unreached and times out
    assert step is not None and step.abort is not None
    assert "from its end point" in step.abort and "diverging" not in step.abort


def test_a_phase_waits_for_its_end_tolerance_then_times_out() -> None:
    m = Mission(
        "t",
        (
            Segment(
                "hover",
                Hover((0.0, 0.0, 1.0), duration_s=1.0),
                end_tolerance_m=0.05,
                settle_timeout_s=0.5,
            ),
        ),
        takeoff_altitude_m=1.0,
        takeoff_s=1.0,
    )
    runner = MissionRunner(plan(m, (0.0, 0.0, 0.0)))
    fly(runner, 0.01, 10_000, offset=0.0)  # takeoff ends within tolerance
    runner = MissionRunner(plan(m, (0.0, 0.0, 0.0)))
    runner.index = 1
    for _ in range(149):
        s = runner.step(0.01, (0.1, 0.0, 1.0))
        assert s.abort is None and runner.index == 1
    s = runner.step(0.02, (0.1, 0.0, 1.0))
    assert s.abort is not None and "from its end point" in s.abort


def test_hold_freezes_the_mission_clock_and_the_reference_at_rest() -> None:
    m = Mission(
        "t",
        (Segment("line", Line((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), 4.0, 0.5)),),
        takeoff_altitude_m=1.0,
    )
    runner = MissionRunner(plan(m, (0.0, 0.0, 0.0)))
    runner.index = 1
    s1 = runner.step(1.0, (0.5, 0.0, 1.0))
    s2 = runner.step(1.0, s1.ref.p, hold=True)
    assert s2.t_phase == s1.t_phase and s2.ref.p == s1.ref.p and s2.ref.v == (0.0, 0.0, 0.0)


def test_an_endless_segment_needs_a_duration() -> None:
    with pytest.raises(ValueError, match="give duration_s"):
        Segment("forever", Hover((0.0, 0.0, 1.0)))


def write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("body", "key", "rule"),
    [
        ("name: x\nsegments: []\n", "schema", "required key missing"),
        ("schema: offboard.mission/1\nname: x\nsegments: []\n", "segments", "at least 1"),
        ("schema: offboard.mission/1\nname: x\nspeed: 3\nsegments: []\n", "speed", "unknown key"),
        (
            "schema: offboard.mission/1\nname: x\nsegments:\n  - trajectory: {type: ch3_circle}\n",
            "segments[0].duration_s",
            "lasts forever",
        ),
        (
            "schema: offboard.mission/1\nname: x\nsegments:\n"
            "  - trajectory: {type: circle, center: [0, 0, 1], radius_m: -1, period_s: 5}\n"
            "    duration_s: 5\n",
            "segments[0].trajectory.radius_m",
            "> 0",
        ),
        (
            "schema: offboard.mission/1\nname: x\ntakeoff: {altitude_m: 3}\nsegments:\n"
            "  - trajectory: {type: hover, p: [0, 0, 1], duration_s: 1}\n",
            "takeoff.altitude_m",
            "<= 2.4",
        ),
    ],
)
def test_bad_mission_files_name_file_key_and_rule(
    tmp_path: Path, body: str, key: str, rule: str
) -> None:
    p = write(tmp_path, "m.yaml", body)
    with pytest.raises(ConfigError) as exc:
        load_mission(p)
    assert exc.value.file == str(p) and exc.value.key == key and rule in exc.value.rule


RUN_OK = """schema: offboard.service/1
mission: {mission}
link: {{url: "udpin://127.0.0.1:14540"}}
"""


@pytest.mark.parametrize(
    ("extra", "key", "rule"),
    [
        ("loop: {rate_hz: 400}\n", "loop.rate_hz", "<= 250"),
        ("loop: {rate: 100}\n", "loop.rate", "unknown key"),
        ("controller: {name: lqr}\n", "controller.name", "expected one of"),
        ("safety: {max_tilt_deg: 80}\n", "safety.max_tilt_deg", "<= 60"),
        ("safety: {hold_after_s: 3, land_after_s: 1}\n", "safety", "staleness"),
        ("commands: {enabled: true}\n", "commands.credentials", "authentication"),
        ("vehicle: nowhere.yaml\n", "vehicle", "file not found"),
    ],
)
def test_bad_run_configs_name_file_key_and_rule(
    tmp_path: Path, extra: str, key: str, rule: str
) -> None:
    mission = MISSIONS[0]
    p = write(tmp_path, "run.yaml", RUN_OK.format(mission=mission) + extra)
    with pytest.raises(ConfigError) as exc:
        load_service_config(p)
    assert exc.value.file == str(p) and exc.value.key == key and rule in exc.value.rule


def test_a_bad_link_url_is_named_at_load(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "run.yaml",
        f"schema: offboard.service/1\nmission: {MISSIONS[0]}\nlink: {{url: 'tcp://x:1'}}\n",
    )
    with pytest.raises(ConfigError, match=r"link\.url: .*unknown scheme 'tcp'"):
        load_service_config(p)


def test_a_bad_mission_inside_a_run_config_names_both_files(tmp_path: Path) -> None:
    m = write(tmp_path, "m.yaml", "schema: offboard.mission/1\nname: x\nsegments: 3\n")
    p = write(tmp_path, "run.yaml", f"schema: offboard.service/1\nmission: {m}\n")
    with pytest.raises(ConfigError) as exc:
        load_service_config(p)
    assert str(p) in str(exc.value) and str(m) in str(exc.value) and "segments" in str(exc.value)


def test_a_segment_offset_moves_the_whole_trajectory(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "m.yaml",
        "schema: offboard.mission/1\nname: x\nsegments:\n"
        "  - trajectory: {type: ch5_path}\n    offset_m: [0.1, 0, 0.8]\n",
    )
    seg = load_mission(p).segments[0]
    a, b = seg.trajectory.at(35.0), Ch5Path().at(35.0)
    assert a.p == pytest.approx((b.p[0] + 0.1, b.p[1], b.p[2] + 0.8)) and a.v == b.v
    s = seg.trajectory.sample([0.0, 35.0])
    assert s.p[1] == pytest.approx(a.p)
