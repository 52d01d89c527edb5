"""``offboard identify flight`` on a real PX4 v1.16 ULog of SIH (tests/data/px4-sih)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.app import cli
from offboard.app.cmd_identify import from_ulog
from offboard.config.vehicle import load_vehicle
from offboard.core.ident import px4_log as pl
from offboard.io.ulog import Topic, Ulog, UlogError, read_ulog

DATA = Path(__file__).parent / "data" / "px4-sih"
NOGUST = DATA / "service-nogust.ulg.xz"
SIH_MASS = 1.0  # SIH's vehicle (its README): mass and inertia
SIH_INERTIA = (0.025, 0.025, 0.030)


@pytest.fixture(scope="module")
def log() -> Ulog:
    return read_ulog(NOGUST, from_ulog.TOPICS)


@pytest.fixture(scope="module")
def result(log: Ulog) -> dict:
    return from_ulog.identify(log, "auto", 0.1, 10, -math.inf, math.inf)


def test_the_log_flies_the_sih_vehicle_of_the_readme(log: Ulog) -> None:
    # the truth the acceptance checks against is the simulator's own parameters
    assert log.param("SIH_MASS") == pytest.approx(SIH_MASS)
    for name, v in zip(("SIH_IXX", "SIH_IYY", "SIH_IZZ"), SIH_INERTIA):
        assert log.param(name) == pytest.approx(v, rel=1e-6)


def test_mass_within_5_percent_and_its_interval_holds_it(result: dict) -> None:
    m = result["mass"].mass_kg
    assert abs(m.value / SIH_MASS - 1.0) < 0.05
    assert m.ci_low <= SIH_MASS <= m.ci_high
    assert m.ci_high - m.ci_low < 0.1  # an interval that says something


def test_each_inertia_within_20_percent_and_its_interval_holds_it(result: dict) -> None:
    assert result["rates"] == "vehicle_angular_velocity_groundtruth"
    for a, truth in zip(result["axes"], SIH_INERTIA):
        e = a["inertia"]
        assert abs(e.value / truth - 1.0) < 0.2, (e, truth)
        assert e.ci_low <= truth <= e.ci_high, (e, truth)
        assert e.ci_high - e.ci_low < 0.4 * truth


def test_the_damper_identified_beside_is_sih_s(result: dict, log: Ulog) -> None:
    # yaw is the cleanest axis: its damping must come out as SIH_KDW
    kdw = log.param("SIH_KDW")
    assert result["axes"][2]["damping"].value == pytest.approx(kdw, rel=0.1)


def test_first_order_lag_is_exact_on_a_ramp() -> None:
    tau = 0.05
    t = np.linspace(0.0, 1.0, 11)  # coarse samples: a hold would lag by half a sample
    u = (2.0 * t)[:, None]
    y = pl.first_order_lag(t, u, tau)[:, 0]
    exact = 2.0 * (t - tau * (1.0 - np.exp(-t / tau)))
    assert np.max(np.abs(y - exact)) < 1e-12


def test_densify_refuses_a_torque_that_is_not_a_multiple_of_the_setpoint() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(100) * 0.02
    u = rng.uniform(0.3, 0.7, (100, 4))
    sp = rng.normal(size=(100, 3))
    assert pl.densify_torque(t, u, 2.0 * sp, t, sp) is not None
    assert pl.densify_torque(t, u, 2.0 * sp + 0.1 * sp**2, t, sp) is None


def test_cli_writes_the_vehicle_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sih.yaml"
    rc = cli.main(["identify", "flight", str(NOGUST), "--write", str(out), "--inertia"])
    assert rc == 0
    v = load_vehicle(out)
    assert abs(v.mass_kg - SIH_MASS) < 0.05
    for got, truth in zip(v.inertia_kg_m2, SIH_INERTIA):
        assert abs(got / truth - 1.0) < 0.2
    assert "I_z" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--window", "nan"], "--window"),
        (["--window", "-1"], "--window"),
        (["--blocks", "1"], "--blocks"),
        (["--t0", "5", "--t1", "2"], "--t0"),
    ],
)
def test_bad_numbers_exit_2_with_one_line(
    extra: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["identify", "flight", str(NOGUST), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_a_corrupt_ulog_is_a_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "x.ulg"
    bad.write_bytes(b"not a ulog at all" * 10)
    with pytest.raises(UlogError, match=r"x\.ulg"):
        read_ulog(bad)
    assert cli.main(["identify", "flight", str(bad)]) == 2


def test_the_lag_is_sih_s_euler_step() -> None:
    # SIH: u += dt / tau (u_sp - u) once per step; the continuous lag used must match it exactly
    m = pl.SihRotorModel(tau_s=0.05, step_s=0.004)
    t = np.arange(200) * m.step_s
    sp = np.where(t >= 0.1, 0.7, 0.3)
    u = np.empty_like(sp)
    u[0] = sp[0]
    for k in range(1, t.size):
        u[k] = u[k - 1] + m.step_s / m.tau_s * (sp[k - 1] - u[k - 1])
    # the set point held over each step: (t0, sp0), (t1 - eps, sp0), (t1, sp1), (t2 - eps, sp1)...
    th = np.repeat(t, 2)[1:]
    th[::2][1:] -= 1e-9
    th = np.sort(th)
    held = np.repeat(sp, 2)[:-1]
    y = pl.first_order_lag(th, held[:, None], m.lag_s())[::2, 0]
    assert np.max(np.abs(y - u[: y.size])) < 1e-6


def test_airborne_needs_the_rotors_to_carry_the_vehicle() -> None:
    # the land detector may never see a landing (a gust on the ground): idle motors are not flight
    t = np.arange(0.0, 10.0, 0.1)
    land = Topic("vehicle_land_detected", np.array([0.0, 1.0]), {"landed": np.array([1.0, 0.0])})
    u = np.where((t > 3.0) & (t < 6.0), 0.5, 0.02)[:, None] * np.ones((1, 4))
    air = from_ulog.Airborne(land, t, u, 0.1, -math.inf, math.inf)(t)
    assert np.all(air == ((t > 3.0) & (t < 6.0)))
