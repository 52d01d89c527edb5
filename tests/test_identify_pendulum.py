"""Trifilar pendulum (eq. 2.34 with T squared) and the geometric model (eq. 2.35-2.36)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard.app.cli import main
from offboard.core.ident import geometry as geo
from offboard.core.ident import pendulum as pe

REPO = Path(__file__).resolve().parents[1]
THESIS_PENDULUM = REPO / "mission_configs" / "bench" / "s500_pendulum.yaml"
THESIS_GEOMETRY = REPO / "mission_configs" / "bench" / "s500_geometry.yaml"


def test_eq_2_34_squares_the_period() -> None:
    # by hand: 1 kg, r = 0.2 m, L = 1 m, T = 2 s -> 0.04 * 4 / (4 pi^2) = 0.0040528
    assert pe.trifilar_inertia(1.0, 0.2, 1.0, 2.0) == pytest.approx(0.16 / (4 * math.pi**2))
    assert pe.trifilar_inertia(1.0, 0.2, 1.0, 4.0) == pytest.approx(
        4 * pe.trifilar_inertia(1.0, 0.2, 1.0, 2.0))


def test_synthetic_pendulum_recovers_known_inertias_within_one_percent() -> None:
    rng = np.random.default_rng(3)
    r, L, md = 0.2, 0.35, 0.09
    k = r**2 / (4 * math.pi**2 * L)
    disc_i = 0.0018
    td = math.sqrt(disc_i / (k * md))
    disc = pe.PeriodSet(tuple(td + 0.002 * rng.standard_normal(5)), 0.001)
    setup = pe.TrifilarSetup(md, disc, radius_m=r, radius_u_m=0.0005, wire_length_m=L,
                             wire_length_u_m=0.001)
    truth = {"x": 0.0131, "y": 0.0128, "z": 0.0241}
    bodies = {a: pe.Load(1.4, pe.PeriodSet(pe.sample_periods(i, 1.4, setup, k, 5, 0.002, rng),
                                           0.001)) for a, i in truth.items()}
    res = pe.identify_trifilar(setup, bodies)
    assert res.k_source == "measured r and L"
    for a, i in truth.items():
        e = res.bodies[a]
        assert e.value_kg_m2 == pytest.approx(i, rel=0.01)
        assert abs(e.value_kg_m2 - i) < 4 * e.u_kg_m2  # the stated uncertainty covers the error
        assert 0 < e.u_kg_m2 < 0.02 * i


def test_uncertainty_grows_with_the_scatter_of_repetitions() -> None:
    setup = pe.TrifilarSetup(0.09, pe.PeriodSet((2.68,)), radius_m=0.2, wire_length_m=0.35)
    tight = pe.identify_trifilar(setup, {"z": pe.Load(1.354, pe.PeriodSet((2.45, 2.451, 2.452)))})
    loose = pe.identify_trifilar(setup, {"z": pe.Load(1.354, pe.PeriodSet((2.40, 2.45, 2.50)))})
    assert loose.bodies["z"].u_kg_m2 > 10 * tight.bodies["z"].u_kg_m2


def test_thesis_table_2_1_is_reproduced_at_its_printed_precision(tmp_path: Path) -> None:
    out = tmp_path / "v.yaml"
    rc = main(["identify", "pendulum", str(THESIS_PENDULUM), "--json", "--write", str(out)])
    assert rc == 0
    doc = yaml.safe_load(out.read_text())
    ine = doc["inertia_kg_m2"]["value"]
    # rounded to the leading digit of the 95 % half-width, the tool's numbers ARE Table 2.1
    assert ine == [0.0126, 0.0125, 0.0235]
    assert "eq. 2.34" in doc["inertia_kg_m2"]["source"]
    assert doc["mass_kg"]["value"] == 1.354  # untouched numbers keep their values


def test_pendulum_cli_reports_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "pendulum", str(THESIS_PENDULUM), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["k_source"] == "reference body"
    assert rep["axes"]["z"]["value_kg_m2"] == pytest.approx(0.02348, abs=2e-5)
    for a, printed in zip("xyz", (0.0126, 0.0125, 0.0235)):  # unrounded: within half a digit
        assert abs(rep["axes"][a]["value_kg_m2"] - printed) <= 0.00005


def test_round_to_uncertainty_keeps_the_digits_the_interval_supports() -> None:
    assert pe.round_to_uncertainty(0.012637, 7.1e-5) == 0.0126
    assert pe.round_to_uncertainty(0.012637, 4e-6) == 0.012637
    assert pe.round_to_uncertainty(1.234, 0.0) == 1.234


def test_s500_vehicle_file_is_what_the_pendulum_tool_writes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    out = tmp_path / "s500.yaml"
    rel = "mission_configs/bench/s500_pendulum.yaml"
    assert main(["identify", "pendulum", rel, "--vehicle", "s500", "--write", str(out)]) == 0
    assert out.read_text() == (REPO / "mission_configs" / "vehicles" / "s500.yaml").read_text()


def test_pendulum_file_with_an_unknown_key_names_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = yaml.safe_load(THESIS_PENDULUM.read_text())
    doc["axes"]["x"]["period"] = 1.8
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    assert main(["identify", "pendulum", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "axes.x.period" in err


def test_pendulum_without_geometry_or_reference_is_refused() -> None:
    setup = pe.TrifilarSetup(0.09, pe.PeriodSet((2.68,)))
    with pytest.raises(ValueError, match="radius_m and wire_length_m or a reference"):
        pe.identify_trifilar(setup, {"z": pe.Load(1.354, pe.PeriodSet((2.45,)))})


def test_geometry_as_printed_by_hand() -> None:
    g = geo.GeometryModel(0.7662, 0.08, 0.085, 0.0704, 0.18, 0.0766, 0.014, 0.0, 0.225)
    r = geo.geometry_inertia(g)
    # eq. 2.35 by hand: 4 (0.0766 0.014^2 / 2 + 0.0766 0.225^2) + 0.7662 0.08^2 / 2
    #                   + 0.0704 0.18^2 (1/3 + 1)
    izz = 4 * (0.0766 * 0.014**2 / 2 + 0.0766 * 0.225**2) + 0.7662 * 0.0064 / 2 \
        + 0.0704 * 0.0324 * (4 / 3)
    assert r.izz_kg_m2 == pytest.approx(izz)
    assert r.izz_kg_m2 == pytest.approx(0.021035, abs=1e-6)
    assert r.ixx_kg_m2 == r.iyy_kg_m2 == pytest.approx(0.010979, abs=1e-6)
    r4 = geo.geometry_inertia(geo.GeometryModel(0.7662, 0.08, 0.085, 0.0704, 0.18, 0.0766,
                                                0.014, 0.0, 0.225, n_arms=4))
    assert r4.izz_kg_m2 - r.izz_kg_m2 == pytest.approx(3 * r.parts_zz["arms"])


def test_geometry_cli_compares_with_table_2_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "geometry", str(THESIS_GEOMETRY), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["table_2_2"] == [0.0122, 0.0122, 0.0232]
    ixx, _, izz = rep["inertia_kg_m2"]
    # as printed (arm terms once) the model falls about 10 % short of Table 2.2
    assert -0.12 < ixx / 0.0122 - 1 < -0.08
    assert -0.11 < izz / 0.0232 - 1 < -0.07
    assert rep["alternative"]["n_arms"] == 4
    assert rep["model_mass_kg"] == pytest.approx(1.143, abs=1e-3)


def test_offset_rod_arms_by_hand_land_near_table_2_2(
        capsys: pytest.CaptureFixture[str]) -> None:
    g = geo.GeometryModel(0.7662, 0.08, 0.085, 0.0704, 0.18, 0.0766, 0.014, 0.0, 0.225,
                          n_arms=4, arm_model="offset-rod")
    r = geo.geometry_inertia(g)
    # by hand: 4 x 0.0704 (0.18^2 / 12 + 0.135^2) about z, half of it about x
    assert r.parts_zz["arms"] == pytest.approx(4 * 0.0704 * (0.0027 + 0.018225))
    assert r.parts_xx["arms"] == pytest.approx(r.parts_zz["arms"] / 2)
    assert main(["identify", "geometry", str(THESIS_GEOMETRY), "--json"]) == 0
    rod = json.loads(capsys.readouterr().out)["offset_rod"]["inertia_kg_m2"]
    assert abs(rod[0] / 0.0122 - 1) < 0.03 and abs(rod[2] / 0.0232 - 1) < 0.04


def test_stopwatch_times_over_n_oscillations_are_divided_by_n(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = yaml.safe_load(THESIS_PENDULUM.read_text())
    doc["axes"]["z"] = {"mass_kg": 1.354, "times_s": [24.50, 24.52, 24.54], "oscillations": 10,
                        "resolution_s": 0.01}
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(doc))
    assert main(["identify", "pendulum", str(p), "--json"]) == 0
    z = json.loads(capsys.readouterr().out)["axes"]["z"]
    assert z["period_s"] == pytest.approx(2.452)
    # the mean of three, s = 0.02 s over 10 oscillations: u(T) = sqrt(0.002^2/3 + 0.001^2/12)
    assert z["period_u_s"] == pytest.approx(math.sqrt(0.002**2 / 3 + 0.001**2 / 12))
