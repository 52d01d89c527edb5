"""Vehicle parameters from flight logs: the simulator's own logs and a noisier generator."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offboard.app.cli import main
from offboard.config.vehicle import load_vehicle, load_vehicle_provenance
from offboard.core import model
from offboard.core.ident import flight as fl
from offboard.io.flightlog import read_flight_log
from tests.test_identify_flightgen import FILE_PARAMS, simulate_flight

S500_MASS = 1.354


def identify(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    capsys.readouterr()
    assert main(["identify", "flight", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def sim_log_heavy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`offboard sim circle --mass-scale 1.1 --sensing noisy --log LOG` (30 s)."""
    log = tmp_path_factory.mktemp("sim") / "circle_heavy.jsonl"
    rc = main(["sim", "circle", "--mass-scale", "1.1", "--sensing", "noisy", "--duration", "30",
               "--log", str(log), "--json"])
    assert rc == 0 and log.is_file()
    return log


@pytest.mark.parametrize("method", ["imu", "velocity"])
def test_acceptance_simulated_flight_10pct_heavier_recovers_mass_within_3pct(
        sim_log_heavy: Path, capsys: pytest.CaptureFixture[str], method: str) -> None:
    rep = identify(capsys, str(sim_log_heavy), "--method", method)["thrust"]
    m_true = 1.1 * S500_MASS
    assert abs(rep["mass_kg"]["value"] / m_true - 1) < 0.03
    assert abs(rep["hover_thrust_n"]["value"] / (m_true * 9.81) - 1) < 0.03
    assert rep["file_mass_kg"] == S500_MASS


@pytest.fixture(scope="module")
def gen_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("gen")
    logs = {"heavy": d / "heavy.jsonl", "weak": d / "weak.jsonl", "inertia": d / "inertia.jsonl",
            "inertia_dense": d / "inertia_dense.jsonl"}
    simulate_flight(logs["heavy"], mass_scale=1.1, seed=1)
    simulate_flight(logs["weak"], thrust_scale=0.9, seed=2)
    simulate_flight(logs["inertia"], inertia_scale=1.2, seed=3)
    simulate_flight(logs["inertia_dense"], inertia_scale=1.2, seed=3, act_every=2)
    return logs


@pytest.mark.parametrize("method", ["imu", "velocity"])
def test_noisy_imu_and_estimates_still_give_the_mass_within_3pct(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str], method: str) -> None:
    rep = identify(capsys, str(gen_logs["heavy"]), "--method", method)["thrust"]
    m = rep["mass_kg"]
    assert abs(m["value"] / (1.1 * S500_MASS) - 1) < 0.03
    assert m["ci95_low"] < m["value"] < m["ci95_high"]
    if method == "velocity":  # unbiased route: the interval covers the truth
        assert m["ci95_low"] <= 1.1 * S500_MASS <= m["ci95_high"]


def test_accelerometer_bias_measured_on_the_ground_is_removed(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "ground.jsonl"
    simulate_flight(log, mass_scale=1.1, seed=4, ground_s=2.0, duration_s=22.0,
                    accel_bias=0.03)
    rep = identify(capsys, str(log))["thrust"]
    assert rep["accel_bias_z_m_s2"] == pytest.approx(0.03, abs=0.005)
    assert rep["rest_samples"] > 500
    fixed = abs(rep["mass_kg"]["value"] / (1.1 * S500_MASS) - 1)
    kept = identify(capsys, str(log), "--keep-bias")["thrust"]
    assert kept["accel_bias_z_m_s2"] is None
    assert fixed < 0.001 < abs(kept["mass_kg"]["value"] / (1.1 * S500_MASS) - 1)


def test_weak_propellers_show_as_a_thrust_scale_and_rescale_the_motor_curve(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "weak.yaml"
    # the commanded thrust (what the service knows) against the measured specific force
    rep = identify(capsys, str(gen_logs["weak"]), "--source", "cmd", "--attribute",
                   "thrust-scale", "--write", str(out))["thrust"]
    s = rep["thrust_scale"]["value"]
    assert abs(s / 0.9 - 1) < 0.03
    v, v0 = load_vehicle(out), load_vehicle("s500")
    assert v.mass_kg == v0.mass_kg
    for pwm in (1300.0, 1500.0, 1800.0):  # the new curve gives s times the force
        new = model.force_from_pwm(v.motor, pwm)
        assert new == pytest.approx(s * model.force_from_pwm(v0.motor, pwm), rel=1e-9)
    assert "thrust scale" in load_vehicle_provenance(out)["motor.a2"]
    # the rotor forces themselves (what the simulator logs) see the true mass instead
    rep_a = identify(capsys, str(gen_logs["weak"]), "--source", "actuators")["thrust"]
    assert abs(rep_a["mass_kg"]["value"] / S500_MASS - 1) < 0.03


def test_inertia_20pct_high_is_recovered_within_5pct(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "v.yaml"
    rep = identify(capsys, str(gen_logs["inertia"]), "--inertia", "--write", str(out))
    truth = [1.2 * i for i in FILE_PARAMS.inertia_kg_m2]
    for est, ti in zip(rep["inertia"]["inertia_kg_m2"], truth):
        assert abs(est["value"] / ti - 1) < 0.05
        # statistical interval only: force records at the tick rate add about 1 % of bias
        assert est["ci95_low"] < est["value"] < est["ci95_high"]
        assert est["ci95_high"] - est["ci95_low"] < 0.05 * ti
    written = load_vehicle(out).inertia_kg_m2
    assert all(abs(w / ti - 1) < 0.05 for w, ti in zip(written, truth))
    assert "rate increments" in load_vehicle_provenance(out)["inertia_kg_m2"]


def test_rotor_forces_logged_at_the_imu_rate_give_intervals_that_cover_the_truth(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    rep = identify(capsys, str(gen_logs["inertia_dense"]))
    truth = [1.2 * i for i in FILE_PARAMS.inertia_kg_m2]
    for est, ti in zip(rep["inertia"]["inertia_kg_m2"], truth):
        assert abs(est["value"] / ti - 1) < 0.01
        assert est["ci95_low"] <= ti <= est["ci95_high"]


def test_mass_is_written_with_its_provenance(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "v.yaml"
    rep = identify(capsys, str(gen_logs["heavy"]), "--write", str(out))
    assert load_vehicle(out).mass_kg == pytest.approx(rep["thrust"]["mass_kg"]["value"])
    prov = load_vehicle_provenance(out)["mass_kg"]
    assert "offboard identify flight" in prov and "95 % CI" in prov


def test_a_log_without_actuators_gives_thrust_but_says_why_no_inertia(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    src = gen_logs["heavy"].read_text().splitlines()
    stripped = tmp_path / "service_like.jsonl"
    stripped.write_text("\n".join(ln for ln in src if '"type":"actuators"' not in ln) + "\n")
    rep = identify(capsys, str(stripped))
    assert rep["thrust"]["thrust_source"].startswith("tick cmd.thrust_n")
    assert abs(rep["thrust"]["mass_kg"]["value"] / (1.1 * S500_MASS) - 1) < 0.03
    assert "no actuators records" in rep["inertia"]["error"]


def test_a_broken_log_line_is_named(gen_logs: dict[str, Path], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    lines = gen_logs["heavy"].read_text().splitlines()
    lines[5] = lines[5][:20]
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["identify", "flight", str(bad)]) == 2
    assert f"{bad}:6: bad JSON" in capsys.readouterr().err


def test_too_short_a_flight_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "short.jsonl"
    simulate_flight(log, duration_s=0.1)
    _meta, recs = read_flight_log(log)
    series = fl.extract_series(recs)
    with pytest.raises(fl.FlightDataError, match=r"too few|only"):
        fl.identify_thrust(series, FILE_PARAMS, use_imu=False)


def test_an_external_pitch_disturbance_is_not_written_as_an_inertia(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "gusty.jsonl"
    simulate_flight(log, duration_s=10.0, d_euler_amp=8.0, seed=5)
    out = tmp_path / "v.yaml"
    assert main(["identify", "flight", str(log), "--inertia", "--write", str(out)]) == 2
    assert "inertia not written" in capsys.readouterr().err
    assert not out.exists()


def test_pwm_outputs_of_a_service_log_go_through_the_motor_curve(
        gen_logs: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A service log has PX4's PWM outputs, computed from the FILE's curve, while the weak
    propellers give 0.9 of the force: the curve's scale shows up as 0.9."""
    curve = FILE_PARAMS.motor
    out_lines = []
    for line in gen_logs["weak"].read_text().splitlines():
        rec = json.loads(line)
        if rec.get("type") == "actuators":
            rec = {"type": "actuators", "t": rec["t"],
                   "pwm_us": [model.pwm_from_force(curve, f / 0.9) for f in rec["forces_n"]]}
        out_lines.append(json.dumps(rec))
    log = tmp_path / "pwm.jsonl"
    log.write_text("\n".join(out_lines) + "\n")
    rep = identify(capsys, str(log), "--source", "actuators")
    assert rep["thrust"]["thrust_source"] == "actuators pwm_us through the motor curve"
    assert abs(rep["thrust"]["thrust_scale"]["value"] / 0.9 - 1) < 0.03
