"""Scenario regressions on the simulator's acceptance figures (`offboard sim --json`)."""

from __future__ import annotations

import json
import math

import pytest

from offboard.app.cli import main
from offboard.config.scenario import list_scenarios, load_scenario
from offboard.sim.closed_loop import run


def _sim_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:  # type: ignore[type-arg]
    assert main(["sim", *args, "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1  # exactly one JSON object on stdout
    return json.loads(out[0])  # type: ignore[no-any-return]


def test_ch3_circle_gust_bsmc_ndo_at_1khz(capsys: pytest.CaptureFixture[str]) -> None:
    m = _sim_json(capsys, "ch3-circle-gust", "--controller", "bsmc", "--observer", "ndo",
                  "--rate", "1000")
    assert m["pos_max_m"]["norm"] <= 0.09
    assert m["pos_rms_m"]["x"] <= 0.045 and m["pos_rms_m"]["y"] <= 0.045
    for key in ("scenario", "controller", "observer", "rate_hz", "inner_rate_hz", "duration_s",
                "wall_s", "realtime_factor", "pos_rms_m", "pos_max_m", "att_rms_rad",
                "thrust_max_n", "rotor_force_range_n", "feasibility_violations",
                "observer_error"):
        assert key in m
    for ch in ("dx", "dy", "dz", "droll", "dpitch", "dyaw"):
        assert set(m["observer_error"][ch]) >= {"convergence_s", "max_abs_after_5s"}
    assert m["feasibility_violations"] == 0
    assert not m["diverged"]


def test_standard_backstepping_is_left_a_metre_off_by_the_gust(
    capsys: pytest.CaptureFixture[str],
) -> None:
    m = _sim_json(capsys, "ch3-circle-gust", "--controller", "backstepping", "--observer", "none")
    assert m["pos_max_m"]["norm"] >= 1.5
    assert m["observer_error"] is None


def test_ch3_circle_gust_at_100_hz_both_loops() -> None:
    sc = load_scenario("ch3-circle-gust")
    m = run(sc, controller="bsmc", observer="ndo", rate_hz=100, inner_rate_hz=100,
            keep_series=False).metrics
    assert m["pos_max_m"]["norm"] <= 0.13


def test_ch5_path_chaotic1_smc_ndo() -> None:
    sc = load_scenario("ch5-path-chaotic1")
    m = run(sc, controller="smc", observer="ndo", rate_hz=1000, keep_series=False).metrics
    assert m["pos_max_m"]["norm"] <= 0.03


@pytest.mark.parametrize("name", ["takeoff-hover-land", "translation", "circle"])
def test_flight_scenarios_fly_with_their_defaults(name: str) -> None:
    sc = load_scenario(name)
    m = run(sc, keep_series=False).metrics
    assert not m["diverged"]
    assert m["pos_max_m"]["norm"] < 0.3


def test_every_shipped_scenario_short_run_is_finite() -> None:
    for name in list_scenarios():
        m = run(load_scenario(name), duration_s=1.0, keep_series=False).metrics
        assert math.isfinite(m["pos_rms_m"]["norm"]), name


def test_plots_and_compare_write_figures(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    assert main(["sim", "ch3-circle-gust", "--duration", "6", "--compare",
                 "bsmc/ndo,backstepping/none", "--plot", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [m["controller"] for m in out] == ["bsmc", "backstepping"]
    names = sorted(p.name for p in tmp_path.iterdir())
    for stem in ("position", "path3d", "position-errors", "attitude", "inputs", "disturbances"):
        assert f"ch3-circle-gust-{stem}.png" in names
    assert all(p.stat().st_size > 5000 for p in tmp_path.iterdir())


def test_a_bad_scenario_name_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert "no-such-scenario" in err
