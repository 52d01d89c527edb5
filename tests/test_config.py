"""Config files: every shipped YAML loads; malformed files give errors naming file, key, rule."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.config.errors import ConfigError
from offboard.config.gains import dump_gains, gains_to_dict, load_gains
from offboard.config.paths import config_dir, resolve
from offboard.config.scenario import Scenario, list_scenarios, load_scenario
from offboard.config.vehicle import dump_vehicle, load_vehicle, load_vehicle_provenance
from offboard.core.disturbances import Chaotic, Gust
from offboard.core.gains import Gains, PositionGains
from offboard.core.trajectory import Ch3Circle, Ch5Path
from offboard.core.types import VehicleParams

ROOT = Path(__file__).resolve().parents[1] / "mission_configs"


def _files(kind: str) -> list[Path]:
    return sorted((ROOT / kind).glob("*.yaml"))


@pytest.mark.parametrize("path", _files("scenarios"), ids=lambda p: p.stem)
def test_every_scenario_loads_and_builds_its_disturbance(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.duration_s > sc.metrics_from_s
    assert sc.inner_rate_hz >= sc.rate_hz and sc.plant_rate_hz >= sc.inner_rate_hz
    dist = sc.build_disturbance()
    dp, de = dist.at(0.5 * sc.duration_s)
    assert all(math.isfinite(v) for v in (*dp, *de))
    ref = sc.trajectory.at(0.0)
    assert math.dist(ref.p, sc.initial_state.p_L) < 1e-9 or ref.p[2] <= 0.0


def test_scenarios_pickle_for_worker_processes() -> None:
    import pickle

    for name in ("ch3-circle-gust", "ch5-path-chaotic1", "circle"):
        sc = load_scenario(name)
        back = pickle.loads(pickle.dumps(sc))
        assert back.trajectory.at(7.0) == sc.trajectory.at(7.0)
        assert back.build_disturbance().at(7.0) == sc.build_disturbance().at(7.0)
        assert pickle.loads(pickle.dumps(sc.build_disturbance())).at(3.0) == (
            sc.build_disturbance().at(3.0)
        )


@pytest.mark.parametrize("path", _files("vehicles"), ids=lambda p: p.stem)
def test_every_vehicle_file_loads(path: Path) -> None:
    v = load_vehicle(path)
    assert v.mass_kg > 0 and min(v.inertia_kg_m2) > 0


@pytest.mark.parametrize("path", _files("gains"), ids=lambda p: p.stem)
def test_every_gains_file_loads(path: Path) -> None:
    assert isinstance(load_gains(path), Gains)


def test_the_shipped_scenarios_are_all_there() -> None:
    names = set(list_scenarios())
    assert {
        "ch3-circle-gust", "ch5-path-chaotic1", "ch5-path-chaotic2", "ch5-path-linear",
        "ch5-path-constant", "takeoff-hover-land", "translation", "circle",
    } <= names


def test_s500_gives_the_design_parameters() -> None:
    v = load_vehicle("s500")
    assert v.mass_kg == 1.354
    assert v.inertia_kg_m2 == (0.0126, 0.0125, 0.0235)
    assert v.arm_m == 0.225
    assert v.rotor_inertia_kg_m2 == 3.357e-5
    assert v.gravity_m_s2 == 9.81
    assert v.thrust_factor == 1.4e-5
    assert v.drag_ratio_m == pytest.approx(1 / 72.17, rel=1e-4)
    assert (v.motor.a2, v.motor.a1, v.motor.a0) == (-13.0701, 227.6249, 1036.3)
    assert (v.motor.pwm_min_us, v.motor.pwm_max_us) == (1000.0, 2000.0)
    assert v.layout == "x" and v.name == "s500"
    prov = load_vehicle_provenance("s500")
    assert "eq. 2.37" in prov["motor.a2"] and "Table 2.1" in prov["mass_kg"]


def test_thesis_gains_are_table_3_2_and_corrected_table_4_1() -> None:
    g = load_gains("thesis")
    assert g.controller.position.k1 == (2.0313, 2.0313, 2.216)
    assert g.controller.position.k2 == (0.0313, 0.0313, 0.216)
    assert g.controller.attitude.k1 == (12.861,) * 3
    assert g.controller.attitude.k2 == (10.861,) * 3
    assert g.controller.attitude.a == (0.7,) * 3
    assert (g.observer.ndo.l_p, g.observer.ndo.l_theta) == (15.0, 20.0)
    sto = g.observer.sto
    assert (sto.lambda_p, sto.lambda_theta, sto.alpha_p, sto.alpha_theta) == (15, 20, 15, 15)


def test_ch3_scenario_is_the_thesis_setup() -> None:
    sc = load_scenario("ch3-circle-gust")
    assert isinstance(sc.trajectory, Ch3Circle)
    assert isinstance(sc.build_disturbance(), Gust)
    assert sc.vehicle.layout == "plus" and sc.vehicle.mass_kg == 1.354
    assert sc.initial_state.p_L == (0.0, 0.5, 1.0) and sc.start_hover
    assert (sc.rate_hz, sc.inner_rate_hz, sc.duration_s) == (1000.0, 1000.0, 80.0)
    assert (sc.controller, sc.observer, sc.observer_d0) == ("bsmc", "ndo", 0.45)
    assert sc.gains.observer.d0 == 0.45


def test_ch5_scenarios_start_at_the_origin_and_differ_in_disturbance() -> None:
    c1, c2 = load_scenario("ch5-path-chaotic1"), load_scenario("ch5-path-chaotic2")
    for sc in (c1, c2):
        assert isinstance(sc.trajectory, Ch5Path)
        # the thesis' runs: at the origin, rotors at hover, no floor (the path starts at z = 0)
        assert sc.initial_state.p_L == (0.0, 0.0, 0.0) and sc.start_hover and not sc.floor
        assert (sc.controller, sc.observer, sc.vehicle.layout) == ("smc", "ndo", "plus")
    d1, d2 = c1.build_disturbance(), c2.build_disturbance()
    assert isinstance(d1, Chaotic) and isinstance(d2, Chaotic)
    assert d1.at(10.0) != d2.at(10.0)


def test_flight_like_scenarios_stay_inside_the_lab_box() -> None:
    import numpy as np

    for name in ("takeoff-hover-land", "translation", "circle"):
        sc = load_scenario(name)
        assert sc.vehicle.layout == "x" and (sc.rate_hz, sc.inner_rate_hz) == (100.0, 250.0)
        s = sc.trajectory.sample(np.linspace(0.0, sc.duration_s, 2001))
        assert np.abs(s.p[:, :2]).max() <= 1.0 and s.p[:, 2].min() >= 0.0
        assert s.p[:, 2].max() <= 2.5
        assert s.p[-1, 2] == pytest.approx(0.0, abs=1e-9)  # they all land


# --- malformed files --------------------------------------------------------------------------

GOOD = """\
schema: offboard.scenario/1
trajectory: {type: circle, center: [0, 0, 1], radius_m: 0.5, period_s: 20}
duration_s: 30
"""


def _write(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_minimal_scenario_gets_the_documented_defaults(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, GOOD, "mini.yaml"))
    assert isinstance(sc, Scenario) and sc.name == "mini"
    assert sc.initial_state.p_L == (0.5, 0.0, 1.0) and sc.start_hover
    assert (sc.rate_hz, sc.inner_rate_hz, sc.plant_rate_hz) == (100.0, 250.0, 1000.0)
    assert sc.vehicle == load_vehicle("s500")
    assert sc.gains == Gains() and sc.metrics_from_s == 5.0 and sc.floor
    assert sc.build_disturbance().at(3.0) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("text", "key", "rule"),
    [
        (GOOD + "colour: red\n", "colour", "unknown key; allowed:"),
        (GOOD + "rate_hz: fast\n", "rate_hz", "expected a number"),
        (GOOD.replace("radius_m: 0.5", "radius_m: -0.5"), "trajectory.radius_m", "must be > 0"),
        (GOOD.replace("schema: offboard.scenario/1\n", ""), "schema", "required key missing"),
        (GOOD.replace("radius_m: 0.5, ", ""), "trajectory.radius_m", "required key missing"),
        (GOOD + "controller: lqr\n", "controller", "expected one of"),
        (GOOD + "start_hover: 1\n", "start_hover", "expected true or false"),
        (GOOD + "floor: no floor\n", "floor", "expected true or false"),
        (GOOD + "vehicle: {file: s500, layout: hexa}\n", "vehicle.layout", "expected one of"),
        (GOOD + "vehicle: {mass_kg: 0}\n", "vehicle.mass_kg", "must be > 0"),
        (GOOD + "gains: {controller: {position: {k1: [1, 2]}}}\n",
         "gains.controller.position.k1", "expected a list of 3"),
        (GOOD + "gains: {observer: {ndo: {l_p: -1}}}\n", "gains.observer.ndo.l_p", "must be >= 0"),
        (GOOD + "disturbance: {type: chaotic, variant: 5}\n", "disturbance.variant", "<= 2"),
        (GOOD + "sensing: {kind: lidar}\n", "sensing.kind", "expected one of"),
        (GOOD + "sensing: {pos_sigma: 0.1}\n", "sensing.pos_sigma", "unknown key"),
        (GOOD + "model_error: {mass_scale: 0}\n", "model_error.mass_scale", "must be > 0"),
        (GOOD + "inner_rate_hz: 50\n", "inner_rate_hz", "must be >= rate_hz"),
        (GOOD + "initial_state: {p_L: [0, 0, -1]}\n", "initial_state.p_L", "below the floor"),
        (GOOD.replace("duration_s: 30\n", ""), "duration_s", "required key missing"),
        (GOOD + "metrics_from_s: 40\n", "metrics_from_s", "must be < duration_s"),
    ],
)
def test_malformed_scenarios_name_file_key_and_rule(
    tmp_path: Path, text: str, key: str, rule: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    err = info.value
    assert err.file == str(path)
    assert err.key == key
    assert rule in err.rule
    assert str(err).startswith(f"{path}: {key}: ")


def test_yaml_syntax_error_names_the_file_and_line(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD + "rate_hz: [100\ncontroller: bsmc\n")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.file == str(path)
    assert info.value.line is not None and info.value.line >= 4
    assert f"line {info.value.line}" in str(info.value)
    assert "YAML syntax error" in str(info.value)


def test_duplicate_keys_are_errors(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD + "duration_s: 40\n")
    with pytest.raises(ConfigError, match="duplicate key 'duration_s'"):
        load_scenario(path)


def test_exponents_without_a_dot_are_numbers(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD + "gains: {observer: {kdo: {rho: 1e-3}}}\n")
    assert load_scenario(path).gains.observer.kdo.rho == 1e-3


def test_an_unknown_short_name_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"known: .*ch3-circle-gust"):
        load_scenario("no-such-scenario")


def test_a_bad_vehicle_file_names_its_own_file(tmp_path: Path) -> None:
    text = (ROOT / "vehicles" / "s500.yaml").read_text()
    bad = _write(tmp_path, text.replace("arm_m: {value: 0.225", "arm_m: {value: -0.2"), "v.yaml")
    with pytest.raises(ConfigError) as info:
        load_vehicle(bad)
    assert (info.value.file, info.value.key) == (str(bad), "arm_m")
    missing = _write(tmp_path, text.replace("mass_kg:", "#"), "v2.yaml")
    with pytest.raises(ConfigError, match="mass_kg: required key missing"):
        load_vehicle(missing)
    wrapped = _write(tmp_path, text.replace("source:", "origin:", 1), "v3.yaml")
    with pytest.raises(ConfigError, match=r"mass_kg\.origin: unknown key"):
        load_vehicle(wrapped)


def test_scenario_vehicle_reference_is_resolved_next_to_the_scenario(tmp_path: Path) -> None:
    text = (ROOT / "vehicles" / "s500.yaml").read_text().replace("1.354", "1.6")
    _write(tmp_path, text, "heavy.yaml")
    sc = load_scenario(_write(tmp_path, GOOD + "vehicle: {file: heavy.yaml, layout: plus}\n"))
    assert sc.vehicle.mass_kg == 1.6 and sc.vehicle.layout == "plus"


# --- round trips ----------------------------------------------------------------------------------


def test_vehicle_dump_round_trips_with_provenance(tmp_path: Path) -> None:
    v = replace(load_vehicle("s500"), mass_kg=1.41, thrust_factor=1e-5, name="s500-id")
    prov = {**load_vehicle_provenance("s500"), "mass_kg": 'kitchen scale, "2026"'}
    out = tmp_path / "s500-id.yaml"
    dump_vehicle(v, prov, out, header_comment="identified\nby a test")
    assert out.read_text().startswith("# identified\n# by a test\n")
    assert load_vehicle(out) == v
    assert load_vehicle_provenance(out) == prov


@settings(max_examples=25, deadline=None)
@given(
    k1=st.tuples(*[st.floats(0.0, 1e3, allow_subnormal=False)] * 3),
    lp=st.floats(0.0, 1e4, allow_subnormal=False),
    d0=st.floats(-5.0, 5.0, allow_subnormal=False),
)
def test_gains_dump_round_trips(
    tmp_path_factory: pytest.TempPathFactory, k1: tuple[float, float, float], lp: float, d0: float
) -> None:
    g0 = Gains()
    g = replace(
        g0,
        controller=replace(g0.controller, position=PositionGains(k1=k1, form="ch5")),
        observer=replace(g0.observer, d0=d0, ndo=replace(g0.observer.ndo, l_p=lp)),
    )
    out = tmp_path_factory.mktemp("g") / "g.yaml"
    dump_gains(g, out, "tuned")
    assert load_gains(out) == g
    assert gains_to_dict(g)["observer"]["ndo"]["l_p"] == lp


def test_config_dir_follows_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "scenarios").mkdir()
    _write(tmp_path / "scenarios", GOOD, "only.yaml")
    monkeypatch.setenv("OFFBOARD_CONFIG_DIR", str(tmp_path))
    assert config_dir() == tmp_path
    assert list_scenarios() == ["only"]
    assert resolve("scenarios", "only") == tmp_path / "scenarios" / "only.yaml"
    monkeypatch.delenv("OFFBOARD_CONFIG_DIR")
    assert config_dir() == ROOT.resolve()


def test_vehicle_params_defaults_match_the_s500_file() -> None:
    # the dataclass defaults are the S500 too (but plus layout): the file is the source of truth
    assert replace(load_vehicle("s500"), layout="plus") == replace(
        VehicleParams(), drag_ratio_m=0.013856
    )
