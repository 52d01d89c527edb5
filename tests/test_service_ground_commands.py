"""The flight service's ``hold`` / ``start-mission NAME``, the parts without a flight: which
mission file a NAME means, the plan of a mission started in the air (no take-off, a smooth
transfer from where the vehicle is), the geofence check. The flights are in
``sitl_tests/test_ground_commands.py``."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from offboard.app.service.ground_commands import (
    leaves_geofence,
    load_named_mission,
    mission_file,
    plan_in_air,
)
from offboard.config.errors import ConfigError
from offboard.config.mission import load_mission
from offboard.core.mission import MissionRunner, plan
from offboard.core.safety import SafetyLimits

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "mission_configs" / "missions"


def test_a_mission_name_is_a_file_in_the_missions_directory_and_nothing_else() -> None:
    assert mission_file(MISSIONS, "hover") == MISSIONS / "hover.yaml"
    for bad in ("../x", "a/b", "..", ".hover", "..\\x", ""):
        with pytest.raises(ValueError, match="a plain name, no path"):
            mission_file(MISSIONS, bad)
    with pytest.raises(ValueError, match=r"unknown mission 'nosuch': no .*nosuch\.yaml \(known: "):
        mission_file(MISSIONS, "nosuch")
    with pytest.raises(ValueError) as info:
        mission_file(MISSIONS, "nosuch")
    assert "hover" in str(info.value) and "square" in str(info.value)  # the names that exist


def test_an_invalid_mission_file_is_refused_with_the_config_error(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text(
        "schema: offboard.mission/1\nname: bad\nsegments:\n"
        "  - trajectory: {type: hover, p: [0, 0, 1], duration_s: -2}\n"
    )
    with pytest.raises(ConfigError) as info:
        load_named_mission(tmp_path, "bad")
    assert str(info.value).startswith(f"{tmp_path / 'bad.yaml'}: segments[0].trajectory.duration_s")


def test_a_mission_started_in_the_air_has_no_take_off_and_starts_at_rest_where_the_vehicle_is() -> (
    None
):
    m = load_mission(MISSIONS / "square.yaml")
    here = (0.3, -0.2, 1.2)
    phases = plan_in_air(m, here, 0.4, SafetyLimits())
    assert [ph.kind for ph in phases] == ["transfer", "segment", "segment", "landing"]
    assert phases[0].name == "to square"
    r0 = phases[0].trajectory.at(0.0)
    assert math.dist(r0.p, here) < 1e-9 and math.hypot(*r0.v) < 1e-9 and r0.yaw == 0.4
    r1 = phases[0].trajectory.at(phases[0].duration_s)  # arrives at rest at the square's start
    assert math.dist(r1.p, (0.0, 0.0, 1.0)) < 1e-9 and math.hypot(*r1.v) < 1e-9
    # the reference is continuous: no jump anywhere in the transfer
    n = 200
    pts = [phases[0].trajectory.at(phases[0].duration_s * i / n).p for i in range(n + 1)]
    assert max(math.dist(a, b) for a, b in itertools.pairwise(pts)) < 0.01
    # the ground plan of the same mission takes off first
    assert plan(m, (0.0, 0.0, 0.0))[0].kind == "takeoff"
    # and the runner flies it from the first tick: no take-off phase, the transfer at once
    step = MissionRunner(phases).step(0.01, here)
    assert step.phase == "to square" and step.abort is None


def test_a_mission_that_starts_on_the_floor_cannot_be_started_in_the_air(tmp_path: Path) -> None:
    m = load_mission(MISSIONS / "ch5-path.yaml")  # flown 0.8 m up: fine
    assert plan_in_air(m, (0.0, 0.0, 1.0), 0.0, SafetyLimits())[0].kind == "transfer"
    p = tmp_path / "floor.yaml"
    p.write_text(
        "schema: offboard.mission/1\nname: floor\ntakeoff: false\nsegments:\n"
        "  - trajectory: {type: min_jerk, p0: [0, 0, 0], p1: [0, 0, 1], duration_s: 4}\n"
    )
    with pytest.raises(ValueError, match="starts on the floor"):
        plan_in_air(load_mission(p), (0.0, 0.0, 1.0), 0.0, SafetyLimits())


def test_a_mission_leaving_the_geofence_is_refused() -> None:
    m = load_mission(MISSIONS / "square.yaml")  # 0.5 m legs from the centre
    small = SafetyLimits(geofence_min_L=(-0.3, -0.3, -0.2), geofence_max_L=(0.3, 0.3, 2.5))
    with pytest.raises(
        ValueError, match=r"leaves the geofence \(square at .* x = 0.3\d* m > 0.300"
    ):
        plan_in_air(m, (0.0, 0.0, 1.0), 0.0, small)
    assert leaves_geofence(plan_in_air(m, (0.0, 0.0, 1.0), 0.0, SafetyLimits()), small) is not None
    assert leaves_geofence(plan(m, (0.0, 0.0, 0.0)), SafetyLimits()) is None
