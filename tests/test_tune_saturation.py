"""offboard tune: the take-off (startup) flights and the near-saturation and rotor-margin
constraints, from the simulator's counts to the study's comparison, and the CLI's warm start."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from offboard.app import cli
from offboard.config.gains import load_gains
from offboard.sim.closed_loop import NEAR_SATURATION_N
from offboard.tune.cost import CostWeights
from offboard.tune.evaluate import SimTask, run_task
from offboard.tune.executors import SerialExecutor
from offboard.tune.problem import (
    EvalSettings,
    GainsProblem,
    ToyProblem,
    saturation_constraint,
    summarise,
    summarise_trial,
)
from offboard.tune.space import SearchSpace
from offboard.tune.study import completed, open_study, optimise
from tests.support.studies import optuna_study_name

REPO = Path(__file__).resolve().parents[1]
SHORT: dict[str, Any] = {"rate_hz": 100.0, "duration_s": 6.0}


def _fig(ticks: int, frac: float, cost_: float, startup: bool = False,
         diverged: bool = False) -> dict[str, Any]:
    return {"cost": cost_, "pos_rms_norm": 0.04, "pos_max_norm": 0.07, "scenario": "s",
            "saturation_ticks": ticks, "saturation_fraction": frac, "feasibility_violations": 0,
            "diverged": diverged, "tag": {"variant": 0, **({"startup": True} if startup else {})}}


def test_startup_flights_are_short_nominal_tagged_and_have_their_own_seeds() -> None:
    space = SearchSpace("bsmc", "ndo")
    g0 = load_gains("thesis")
    prob = GainsProblem(("ch3-circle-gust",), space, g0, seeds=(100,), variants=2,
                        settings=EvalSettings(sensing="kinect", **SHORT),
                        startup_seeds=(500, 501, 502), startup_duration_s=2.0)
    ts = prob.tasks(space.from_gains(g0))
    main = [t for t in ts if not t.tag.get("startup")]
    start = [t for t in ts if t.tag.get("startup")]
    assert len(main) == 2 and len(start) == 3
    assert [t.seed for t in start] == [500, 501, 502]
    assert all(t.duration_s == 2.0 and t.dist_scale == 1.0 and t.turbulence_sigma == 0.0
               and t.sensing == {"kind": "kinect"} and t.rate_hz == 100.0 for t in start)
    assert all(t.duration_s == 6.0 for t in main)
    with pytest.raises(ValueError, match="startup duration"):
        GainsProblem(("ch3-circle-gust",), space, g0, startup_seeds=(500,),
                     startup_duration_s=0.0).tasks(space.from_gains(g0))


def test_trial_summary_adds_startup_saturation_and_the_constraint_compares_totals() -> None:
    w = CostWeights(w_sat=0.5)
    main = [_fig(10, 0.001, 0.05)]
    base = summarise_trial([*main, _fig(60, 0.02, 0.3, True), _fig(20, 0.01, 0.2, True)], w)
    assert base["saturation_ticks"] == 10 and base["saturation_ticks_all"] == 90
    assert base["startup_saturation_ticks"] == 80 and base["startup_n"] == 2
    assert base["cost"] == pytest.approx(0.05 + 0.5 * 0.015)  # startup J itself is not averaged
    assert summarise_trial(main, w)["cost"] == pytest.approx(0.05)
    worse = summarise_trial([*main, _fig(80, 0.03, 0.3, True), _fig(20, 0.01, 0.2, True)], w)
    better = summarise_trial([*main, _fig(40, 0.01, 0.3, True), _fig(20, 0.01, 0.2, True)], w)
    c = saturation_constraint(1.0)
    assert c(base, base) == pytest.approx(0.0)
    assert c(worse, base) == pytest.approx(110 / 90 - 1.0) and c(worse, base) > 0
    assert c(better, base) == pytest.approx(70 / 90 - 1.0) and c(better, base) < 0
    assert saturation_constraint(0.8)(base, base) == pytest.approx(0.2)
    lost = summarise_trial([*main, _fig(5, 0.001, 100.0, True, diverged=True)], w)
    assert lost["cost"] == w.divergence_cost and c(lost, base) > 0
    # a study without start-up flights compares the main flights' ticks
    assert c(summarise_trial([_fig(20, 0.002, 0.05)], w),
             summarise_trial(main, w)) == pytest.approx(1.0)


def test_startup_saturation_is_deterministic_for_a_seed_and_moves_with_it() -> None:
    g0 = load_gains("thesis")

    def ticks(seed: int, warmup_s: float = 0.0) -> int:
        # started cold (no estimator warm-up) the thesis gains saturate in the first 0.5 s
        t = SimTask("ch3-circle-gust", "bsmc", "ndo", g0, seed, rate_hz=100.0, duration_s=2.0,
                    sensing={"kind": "kinect", "warmup_s": warmup_s})
        return int(run_task(t)["saturation_ticks"])

    a, b, c = ticks(500), ticks(500), ticks(501)
    assert a == b and a > 0
    assert a != c
    # with the estimator warmed up on the hovering vehicle (the default) that artefact is gone
    assert ticks(500, 2.0) == 0


def test_enqueued_points_follow_trial_0(tmp_path: Path) -> None:
    study = open_study(tmp_path / "q.log", "toy", "tpe", 1)
    start = {"x0": 0.5, "x1": 1.0, "x2": 1.0}
    warm = {"x0": 2.0, "x1": 0.3, "x2": 30.0}
    optimise(ToyProblem(), study, SerialExecutor(), 6, batch=3, seed=1, start=start,
             enqueue=[warm])
    done = completed(study)
    assert done[0].params == start and done[1].params == warm
    # resuming does not enqueue them again
    optimise(ToyProblem(), study, SerialExecutor(), 9, batch=3, seed=1, start=start,
             enqueue=[warm])
    assert [t.params for t in completed(study)].count(warm) == 1


def test_tune_cli_with_startup_flights_and_a_warm_start(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    warm = REPO / "mission_configs" / "gains" / "ch3-circle-gust-kinect.yaml"
    out = tmp_path / "s" / "gains.yaml"
    rc = cli.main(["tune", "ch3-circle-gust", "--controller", "bsmc", "--observer", "ndo",
                   "--sensing", "kinect", "--rate", "100", "--duration", "6", "--seeds", "1",
                   "--startup-seeds", "2", "--startup-duration", "1.5", "--sat-limit", "1",
                   "--enqueue", str(warm), "--trials", "2", "--batch", "2", "--workers", "1",
                   "--out", str(out), "--report-seeds", "0", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    study = open_study(tmp_path / "s" / "gains.study.log",
                       optuna_study_name(tmp_path / "s" / "gains.study.log"))
    done = completed(study)
    space = SearchSpace("bsmc", "ndo")
    assert done[1].params == pytest.approx(space.from_gains(load_gains(warm)))
    for t in done:
        a = t.user_attrs
        assert a["startup_n"] == 2
        assert a["saturation_ticks_all"] == a["saturation_ticks"] + a["startup_saturation_ticks"]
    # trial 0 is the baseline: ticks / max(ticks, 1) - 1 is 0, or -1 when it never saturates
    t0 = done[0].user_attrs["saturation_ticks_all"]
    assert done[0].user_attrs["constraint"] == pytest.approx(0.0 if t0 > 0 else -1.0)
    assert summary["best_figures"]["startup_n"] == 2
    assert "start-up flights 2 x 1.5 s" in out.read_text()


def test_near_saturation_constraint_compares_the_margin_and_takes_the_worse_of_both() -> None:
    def attrs(ticks: int, near: int) -> dict[str, Any]:
        return {"saturation_ticks": ticks, "saturation_ticks_all": ticks,
                "near_saturation_ticks": near}

    base = attrs(1, 200)
    near_only = saturation_constraint(None, 1.0)
    assert near_only(attrs(5, 150), base) == pytest.approx(150 / 200 - 1.0)  # ticks ignored
    assert near_only(attrs(0, 260), base) == pytest.approx(0.3)
    both = saturation_constraint(1.0, 1.0)
    assert both(attrs(3, 100), base) == pytest.approx(2.0)  # 3 ticks against 1: infeasible
    assert both(attrs(1, 300), base) == pytest.approx(0.5)  # the margin is worse
    assert both(attrs(0, 100), base) == pytest.approx(-0.5)
    # a baseline never near saturation counts as one tick
    assert near_only(attrs(0, 1), attrs(0, 0)) == pytest.approx(0.0)


def test_margin_constraint_compares_the_mean_rotor_margin_with_trial_0s() -> None:
    def attrs(ticks: int, margin: float | None) -> dict[str, Any]:
        return {"saturation_ticks": ticks, "saturation_ticks_all": ticks,
                "near_saturation_ticks": 10, "rotor_margin_n_mean": margin}

    base = attrs(2, 0.17)
    margin_only = saturation_constraint(None, None, 0.0)
    # in units of the near band (0.5 N): 0.05 N short is 0.1, 0.25 N to spare is -0.5
    assert margin_only(attrs(0, 0.12), base) == pytest.approx(0.1)
    assert margin_only(attrs(9, 0.42), base) == pytest.approx(-0.5)  # ticks ignored
    assert margin_only(base, base) == pytest.approx(0.0)
    # ask for 0.1 N more than trial 0
    assert saturation_constraint(None, None, 0.1)(attrs(0, 0.22), base) == pytest.approx(0.1)
    # with the tick test, the worse of the two
    both = saturation_constraint(1.0, None, 0.0)
    assert both(attrs(4, 0.42), base) == pytest.approx(1.0)
    assert both(attrs(0, 0.12), base) == pytest.approx(0.1)
    # a study begun before the figure existed cannot be compared: infeasible
    assert margin_only(attrs(0, None), base) == 1.0e3


def test_the_simulator_counts_near_saturation_around_every_saturated_tick() -> None:
    g0 = load_gains("thesis")
    fast = SearchSpace("bsmc", "ndo").to_gains(
        {**SearchSpace("bsmc", "ndo").from_gains(g0), "ndo.l_p": 60.0}, g0)
    rows = [run_task(SimTask("ch3-circle-gust", "bsmc", "ndo", g, 10, rate_hz=100.0,
                             duration_s=8.0, sensing={"kind": "noisy"}))
            for g in (g0, fast)]
    for r in rows:
        assert r["near_saturation_ticks"] >= r["saturation_ticks"]
    # a faster observer amplifies the noise: it comes nearer the limits
    assert rows[1]["near_saturation_ticks"] > rows[0]["near_saturation_ticks"] > 0
    # the margin is the flight's extreme: below 0.5 N exactly when a tick came near, below 0
    # exactly when one saturated, and nearer for the faster observer
    for r in rows:
        m = r["rotor_margin_n"]
        assert (m < NEAR_SATURATION_N) == (r["near_saturation_ticks"] > 0)
        assert (m < 0.0) == (r["saturation_ticks"] > 0)
    assert rows[1]["rotor_margin_n"] < rows[0]["rotor_margin_n"]
    s = summarise([{**r, "cost": 0.0, "tag": {}} for r in rows])
    assert s["rotor_margin_n_mean"] == pytest.approx(
        (rows[0]["rotor_margin_n"] + rows[1]["rotor_margin_n"]) / 2)
