"""The service's MAVSDK setting and its pre-flight PX4 parameter check, the ``kill`` command's
parts (validation, the ground CLI's confirmation) and the simulated vehicle's forced disarm in
flight (motors off: it falls). No network here: the end-to-end flights are in sitl_tests."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.app.service.px4_checks import MAX_OF_LOSS_T_S, check_px4_params
from offboard.config.errors import ConfigError
from offboard.config.service import load_service_config
from offboard.io.commands import CommandError, validate_command
from offboard.io.px4 import MavCmd, MavResult, Px4Mode
from offboard.sim.vehicle import SimVehicle, VehicleConfig

ROOT = Path(__file__).resolve().parents[1]
HOVER = ROOT / "mission_configs" / "missions" / "hover.yaml"


def _config(tmp_path: Path, link: str) -> Path:
    p = tmp_path / "run.yaml"
    p.write_text(f"schema: offboard.service/1\nmission: {HOVER}\nlink: {link}\n")
    return p


@pytest.mark.parametrize(
    ("link", "want"),
    [
        ("{url: 'udpin://127.0.0.1:14540'}", "auto"),
        ("{mavsdk: auto}", "auto"),
        ("{mavsdk: on}", "on"),  # YAML 1.1 reads a bare on/off as a boolean
        ("{mavsdk: off}", "off"),
        ("{mavsdk: 'off'}", "off"),
    ],
)
def test_link_mavsdk_is_auto_on_or_off(tmp_path: Path, link: str, want: str) -> None:
    assert load_service_config(_config(tmp_path, link)).link.mavsdk == want


def test_a_bad_link_mavsdk_names_file_key_and_choices(tmp_path: Path) -> None:
    p = _config(tmp_path, "{mavsdk: maybe}")
    with pytest.raises(ConfigError) as exc:
        load_service_config(p)
    assert f"{p}: link.mavsdk: must be one of auto, on, off, got 'maybe'" in str(exc.value)


def test_px4_parameters_defaults_pass_and_report() -> None:
    vals = {
        "COM_OF_LOSS_T": 1.0,
        "COM_OBL_RC_ACT": 0.0,
        "EKF2_EV_CTRL": 3.0,
        "COM_DISARM_LAND": 2.0,
    }
    chk = check_px4_params(vals, vision_to_px4=True)
    assert chk.errors == () and chk.warnings == ()
    assert chk.summary == (
        "COM_OF_LOSS_T 1 s, offboard loss -> Position, EKF2_EV_CTRL 3, COM_DISARM_LAND 2 s"
    )


@pytest.mark.parametrize("loss", [0.0, MAX_OF_LOSS_T_S + 0.5, math.nan, -1.0])
def test_a_long_or_bad_offboard_loss_timeout_refuses_the_flight(loss: float) -> None:
    chk = check_px4_params({"COM_OF_LOSS_T": loss}, vision_to_px4=False)
    assert len(chk.errors) == 1 and chk.errors[0].startswith(f"COM_OF_LOSS_T is {loss:g} s")


def test_risky_failsafe_actions_unfused_vision_and_unread_parameters_are_warned() -> None:
    vals = {
        "COM_OF_LOSS_T": 1.0,
        "COM_OBL_RC_ACT": 6.0,
        "EKF2_EV_CTRL": 0.0,
        "COM_DISARM_LAND": None,
    }
    chk = check_px4_params(vals, vision_to_px4=True)
    assert chk.errors == ()
    assert chk.warnings == (
        "COM_DISARM_LAND not read",
        "COM_OBL_RC_ACT 6 (Terminate) on offboard loss",
        "EKF2_EV_CTRL 0: PX4 does not fuse the forwarded vision position (bits 0 and 1), "
        "so its failsafe has no position to hold",
    )
    # the camera not forwarded to PX4 (PX4's own position in SITL): EKF2_EV_CTRL is moot
    assert len(check_px4_params(vals, vision_to_px4=False).warnings) == 2


def test_kill_is_a_command_without_an_argument() -> None:
    validate_command("kill")
    with pytest.raises(CommandError, match="takes no argument"):
        validate_command("kill", "now")


def test_the_ground_station_sends_kill_only_when_confirmed() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "ground", "send", "kill", "--vehicle", "uav1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2
    assert "stops the motors in flight (the vehicle falls); add --yes to confirm" in r.stderr


def test_the_simulated_vehicle_falls_after_a_forced_disarm_in_flight() -> None:
    v = SimVehicle(VehicleConfig())
    v.set_gps_origin()
    assert v.command(MavCmd.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 1.5)) == MavResult.ACCEPTED
    assert v.command(MavCmd.COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0)) == MavResult.ACCEPTED
    for _ in range(int(6.0 / v.dt)):
        v.step()
    assert v.mode == Px4Mode.AUTO_LOITER and v.true_state.p_L[2] > 1.3
    # a plain disarm in the air is refused (PX4: "Disarming denied: not landed")
    disarm = (0, 0, 0, 0, 0, 0, 0)
    assert v.command(MavCmd.COMPONENT_ARM_DISARM, disarm) == MavResult.TEMPORARILY_REJECTED
    assert v.armed
    kill = (0, 21196, 0, 0, 0, 0, 0)  # MAV_CMD_COMPONENT_ARM_DISARM, force: the kill
    assert v.command(MavCmd.COMPONENT_ARM_DISARM, kill) == MavResult.ACCEPTED
    assert not v.armed
    z, vz = [], []
    for _ in range(int(1.5 / v.dt)):
        v.step()
        assert v.applied_sp.thrust_n == 0.0  # motors commanded off from the first tick
        z.append(v.true_state.p_L[2])
        vz.append(v.true_state.v_L[2])
    assert min(vz) < -4.0  # free fall from 1.5 m: about 5.4 m/s at the floor
    assert z[-1] < 0.01 and not v.armed and max(v.plant.forces) < 1e-3  # rotors spun down
    assert "Disarmed by external command" in [t for _s, t in v.drain_messages()]
