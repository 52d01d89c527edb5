"""offboard tune: the cost, the search space, the optimiser loop (toy optimum, resume, workers)
and the CLI end to end on short simulations."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from offboard.app import cli
from offboard.config.gains import load_gains
from offboard.tune.cost import CostWeights, cost, cost_terms
from offboard.tune.evaluate import SimTask, run_task
from offboard.tune.executors import ProcessExecutor, SerialExecutor, make_executor
from offboard.tune.problem import (
    EvalSettings,
    GainsProblem,
    ToyProblem,
    ToyTask,
    toy_worker,
)
from offboard.tune.space import SearchSpace, poles_ch3
from offboard.tune.study import completed, open_study, optimise
from tests.support.studies import optuna_study_name

REPO = Path(__file__).resolve().parents[1]
SHORT: dict[str, Any] = {"rate_hz": 100.0, "duration_s": 6.0}


def _task(seed: int, sensing: str = "noisy", **kw: Any) -> SimTask:
    return SimTask("ch3-circle-gust", "bsmc", "ndo", load_gains("thesis"), seed,
                   sensing={"kind": sensing}, **SHORT, **kw)


def test_cost_is_deterministic_for_a_fixed_seed_and_moves_with_the_seed() -> None:
    a, b, c = run_task(_task(7)), run_task(_task(7)), run_task(_task(8))
    assert a["cost"] == b["cost"]
    assert a["pos_rms_m"] == b["pos_rms_m"]
    assert a["cost"] != c["cost"]
    assert math.isfinite(a["cost"]) and a["cost"] > a["pos_rms_norm"] > 0.0


def test_cost_terms_weigh_saturation_feasibility_and_divergence() -> None:
    figs = {"pos_rms_norm": 0.05, "pos_max_norm": 0.1, "effort": 0.1,
            "saturation_fraction": 0.0, "infeasible_fraction": 0.0, "diverged": False}
    w = CostWeights()
    base = cost(figs)
    assert base == pytest.approx(0.05 + w.w_max * 0.1 + w.w_effort * 0.1)
    assert cost({**figs, "saturation_fraction": 0.01}) == pytest.approx(base + w.w_sat * 0.01)
    assert cost({**figs, "infeasible_fraction": 0.02}) == pytest.approx(base + w.w_feas * 0.02)
    assert cost({**figs, "diverged": True}) == w.divergence_cost
    assert cost({**figs, "pos_rms_norm": None}) == w.divergence_cost
    assert cost({**figs, "pos_rms_norm": 1e6}) == w.divergence_cost  # capped
    assert cost_terms(figs)["divergence"] == 0.0


def test_critical_structure_keeps_k1_minus_k2_equal_two_and_a_double_pole() -> None:
    space = SearchSpace("bsmc", "ndo", "critical")
    thesis = load_gains("thesis")
    start = space.from_gains(thesis)
    assert start["pos.k2.x"] == pytest.approx(0.0313)
    assert start["ndo.l_p"] == 15.0
    assert start["att.k2.yaw"] == pytest.approx(10.861) and start["att.a.yaw"] == 0.7
    point = {**start, "pos.k2.x": 3.0, "pos.k2.z": 0.5, "att.k2": 20.0, "ndo.l_p": 30.0,
             "att.k2.yaw": 4.0, "att.a.yaw": 0.2}
    g = space.to_gains(point, thesis)
    pos = g.controller.position
    assert pos.k1[0] == pytest.approx(5.0) and pos.k2[0] == 3.0
    assert pos.k1[2] - pos.k2[2] == pytest.approx(2.0)
    # roll and pitch share their gains, yaw has its own
    assert g.controller.attitude.k1 == (22.0, 22.0, 6.0)
    assert g.controller.attitude.a == (start["att.a"], start["att.a"], 0.2)
    assert g.observer.ndo.l_p == 30.0
    assert g.observer.sto == thesis.observer.sto  # untouched families stay
    p1, p2 = poles_ch3(pos.k1[0], pos.k2[0])
    assert p1 == pytest.approx(p2) and p1.real == pytest.approx(-(pos.k1[0] - 1.0))
    assert space.families() == ("controller.position", "controller.attitude", "observer.ndo")
    assert SearchSpace("pid", "none").families() == ("controller.pid",)
    free = SearchSpace("bsmc", "ndo", "free")
    assert "pos.k1.x" in free.names() and len(free.params) == len(space.params) + 5
    with pytest.raises(ValueError, match="missing"):
        space.to_gains({"pos.k2.x": 1.0}, thesis)
    with pytest.raises(ValueError, match="controller"):
        _ = SearchSpace("lqr", "ndo").params


def test_every_controller_observer_pair_has_a_space_that_round_trips() -> None:
    g0 = load_gains("thesis")
    for c in ("backstepping", "bsmc", "smc", "pid"):
        for o in ("none", "ndo", "sto", "kdo"):
            space = SearchSpace(c, o)
            start = space.from_gains(g0)
            assert set(start) == set(space.names())
            again = space.from_gains(space.to_gains(start, g0))
            assert again == pytest.approx(start)


def test_fixed_gains_leave_the_search_and_every_point_flies_them() -> None:
    thesis = load_gains("thesis")
    space = SearchSpace("bsmc", "ndo", fixed=(("att.ff_acc", 0.6), ("ndo.l_p", 30.0)))
    assert "att.ff_acc" not in space.names() and "ndo.l_p" not in space.names()
    assert len(space.params) == len(space.all_params) - 2
    g = space.to_gains(space.from_gains(thesis), thesis)
    assert g.controller.attitude.ff_acc == 0.6 and g.observer.ndo.l_p == 30.0
    # the rest is the point's: here the thesis gains
    assert g.controller.position == thesis.controller.position
    assert g.observer.ndo.l_theta == thesis.observer.ndo.l_theta
    with pytest.raises(ValueError, match=r"'att.kp'.*choose from"):
        SearchSpace("bsmc", "ndo", fixed=(("att.kp", 1.0),))
    with pytest.raises(ValueError, match=r"att.ff_acc: 1.5 is outside \[0, 1\]"):
        SearchSpace("bsmc", "ndo", fixed=(("att.ff_acc", 1.5),))
    with pytest.raises(ValueError, match=r"ndo.l_p.*not searched by bsmc/sto"):
        SearchSpace("bsmc", "sto", fixed=(("ndo.l_p", 10.0),))


def test_a_local_search_space_keeps_within_span_of_its_centre() -> None:
    g0 = load_gains(REPO / "mission_configs" / "gains" / "ch3-circle-gust-kinect.yaml")
    full = SearchSpace("bsmc", "ndo", fixed=(("att.ff_acc", 0.6),))
    centre = full.from_gains(g0)
    local = full.around(centre, 1.5)
    assert local.names() == full.names()
    for p in local.params:
        c = centre[p.name]
        f = next(q for q in full.params if q.name == p.name)
        assert p.low == pytest.approx(max(f.low, c / 1.5))
        assert p.high == pytest.approx(min(f.high, c * 1.5))
        assert p.low <= c <= p.high
    # pos.k2.x = 0.0199 sits near the full space's floor (0.01): a span of 2 stops there
    kx = next(p for p in full.around(centre, 2.0).params if p.name == "pos.k2.x")
    assert kx.low == 0.01 and kx.high == pytest.approx(2.0 * centre["pos.k2.x"])
    # the centre is a point of the local space: the search starts on it
    assert local.from_gains(g0) == pytest.approx(centre)
    # a point outside the box is clipped to it
    far = local.from_gains(load_gains("thesis"))
    assert all(p.low <= far[p.name] <= p.high for p in local.params)
    with pytest.raises(ValueError, match="span: must be > 1"):
        full.around(centre, 1.0)
    with pytest.raises(ValueError, match=r"bounds of att\.a"):
        SearchSpace("bsmc", "ndo", bounds=(("att.a", 3.0, 2.0),))


def test_tune_cli_fixes_gains_and_searches_around_a_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    around = REPO / "mission_configs" / "gains" / "ch3-circle-gust-kinect.yaml"
    out = tmp_path / "l" / "gains.yaml"
    rc = cli.main(["tune", "ch3-circle-gust", "--controller", "bsmc", "--observer", "ndo",
                   "--sensing", "ideal", "--rate", "100", "--duration", "4", "--seeds", "1",
                   "--fix", "att.ff_acc=0.5", "--around", str(around), "--span", "1.2",
                   "--margin-limit", "0", "--trials", "3", "--batch", "3", "--workers", "1",
                   "--out", str(out), "--report-seeds", "0", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["trial0_gains"] == str(around)
    study = open_study(tmp_path / "l" / "gains.study.log",
                       optuna_study_name(tmp_path / "l" / "gains.study.log"))
    done = completed(study)
    space = SearchSpace("bsmc", "ndo", fixed=(("att.ff_acc", 0.5),))
    centre = space.from_gains(load_gains(around))
    # trial 0 is the file searched around; no trial leaves its box or moves the fixed gain
    assert done[0].params == pytest.approx(centre)
    for t in done:
        assert "att.ff_acc" not in t.params
        for name, v in t.params.items():
            assert centre[name] / 1.2 * (1 - 1e-9) <= v <= centre[name] * 1.2 * (1 + 1e-9)
    # the margin constraint: every trial carries its mean margin; trial 0 against itself is 0
    assert all(t.user_attrs["rotor_margin_n_mean"] is not None for t in done)
    assert done[0].user_attrs["constraint"] == 0.0
    g = load_gains(out)
    assert g.controller.attitude.ff_acc == 0.5
    text = out.read_text()
    assert "trial 0 = " + str(around) in text and "fixed att.ff_acc=0.5" in text
    assert "rotor margin >= trial 0's +0 N" in text


@pytest.mark.parametrize("fix, message", [
    ("att.ff_acc", "'att.ff_acc' is not NAME=VALUE"),
    ("att.ff_acc=x", "'att.ff_acc=x' is not NAME=VALUE"),
    ("att.ff_acc=0.5,att.ff_acc=0.6", "att.ff_acc given twice"),
    ("pos.k9=1", "'pos.k9': not searched"),
])
def test_tune_cli_names_a_bad_fix(fix: str, message: str, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["tune", "ch3-circle-gust", "--controller", "bsmc", "--observer", "ndo",
                   "--fix", fix, "--trials", "1", "--out", str(tmp_path / "g.yaml")])
    assert rc == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--around", "no-such"], "no such gain 'no-such'"),
    (["--baseline", "no-such"], "no such gain 'no-such'"),
    (["--enqueue", "no-such"], "no such gain 'no-such'"),
])
def test_tune_cli_names_a_missing_gains_file(extra: list[str], message: str, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["tune", "ch3-circle-gust", "--controller", "bsmc", "--observer", "ndo",
                   *extra, "--trials", "1", "--out", str(tmp_path / "g.yaml")])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("offboard tune: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "g.study.log").exists()


def _toy_study(tmp_path: Path, name: str, executor: Any, trials: int, seed: int = 3) -> Any:
    study = open_study(tmp_path / f"{name}.log", "toy", "tpe", seed)
    return optimise(ToyProblem(), study, executor, trials, batch=4, seed=seed)


def test_a_known_optimal_toy_problem_is_found(tmp_path: Path) -> None:
    res = _toy_study(tmp_path, "toy", SerialExecutor(), 150)
    assert res.n_complete == 150
    assert res.best_value < 0.01  # sum of squared decades from the optimum
    for i, c in enumerate(ToyProblem().optimum):
        assert abs(math.log10(res.best_params[f"x{i}"] / c)) < 0.1


def test_a_constrained_toy_problem_keeps_to_the_feasible_side(tmp_path: Path) -> None:
    study = open_study(tmp_path / "c.log", "toy", "tpe", 2)
    start = {"x0": 0.5, "x1": 1.0, "x2": 1.0}  # trial 0: feasible
    res = optimise(ToyProblem(), study, SerialExecutor(), 60, batch=4, seed=2, start=start,
                   constraint=lambda a, base: a["x0"] - 1.0)  # optimum x0 = 3 is infeasible
    assert res.best_params["x0"] <= 1.0
    assert res.best_params["x0"] > 0.5  # pushed against the bound
    assert res.best_value < toy_worker(ToyTask((0.5, 1.0, 1.0), ToyProblem().optimum))["cost"]
    unconstrained = min(completed(study), key=lambda t: t.value or 0.0)
    assert unconstrained.params["x0"] > 1.0 or unconstrained.number == res.study.best_trial.number


class _Stopping:
    """toy_worker that interrupts the run at its n-th call (as a Ctrl-C would)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.calls = 0

    def __call__(self, task: Any) -> dict[str, Any]:
        self.calls += 1
        if self.calls == self.n:
            raise KeyboardInterrupt
        return toy_worker(task)


def test_an_interrupted_study_resumes_from_its_file_with_the_same_points(
        tmp_path: Path) -> None:
    straight = _toy_study(tmp_path, "straight", SerialExecutor(), 16)
    study = open_study(tmp_path / "broken.log", "toy", "tpe", 3)
    problem = ToyProblem()
    stopping = _Stopping(2 * 9 + 1)  # two tasks per trial: stop inside trial 9 (batch 3)
    object.__setattr__(problem, "worker", stopping)
    with pytest.raises(KeyboardInterrupt):
        optimise(problem, study, SerialExecutor(), 16, batch=4, seed=3)
    assert len(completed(study)) == 8
    # a new process would open the file again: do the same
    resumed_study = open_study(tmp_path / "broken.log", "toy", "tpe", 3)
    resumed = optimise(ToyProblem(), resumed_study, SerialExecutor(), 16, batch=4, seed=3)
    assert resumed.n_complete == 16 and resumed.n_new == 8
    a = [t.params for t in completed(straight.study)]
    b = [t.params for t in completed(resumed.study)]
    assert a == b
    assert resumed.best_value == straight.best_value


def test_one_and_two_workers_give_the_same_study(tmp_path: Path) -> None:
    one = _toy_study(tmp_path, "one", SerialExecutor(), 12)
    pool = ProcessExecutor(2)
    try:
        two = _toy_study(tmp_path, "two", pool, 12)
    finally:
        pool.close()
    assert [t.params for t in completed(one.study)] == [t.params for t in completed(two.study)]
    assert [t.value for t in completed(one.study)] == [t.value for t in completed(two.study)]


def test_gains_problem_tasks_cover_scenarios_seeds_and_variants() -> None:
    space = SearchSpace("bsmc", "ndo")
    g0 = load_gains("thesis")
    prob = GainsProblem(("ch3-circle-gust", "circle"), space, g0, seeds=(1, 2), variants=3,
                        settings=EvalSettings(sensing="noisy", **SHORT))
    ts = prob.tasks(space.from_gains(g0))
    assert len(ts) == 2 * 2 * 3
    assert {(t.scenario, t.seed, t.tag["variant"]) for t in ts} == {
        (s, seed, v) for s in ("ch3-circle-gust", "circle") for seed in (1, 2) for v in range(3)}
    assert all(t.sensing == {"kind": "noisy"} and t.duration_s == 6.0 for t in ts)
    assert {t.dist_scale for t in ts} == {1.0, 1.25}
    assert {t.turbulence_sigma for t in ts} == {0.0, 0.3}


def test_disturbance_variants_change_the_flight() -> None:
    nominal = run_task(_task(1, "ideal"))
    stronger = run_task(_task(1, "ideal", dist_scale=1.5))
    assert stronger["pos_rms_norm"] > nominal["pos_rms_norm"]


def _tune(tmp_path: Path, workers: int, capsys: pytest.CaptureFixture[str],
          report: bool = True) -> dict[str, Any]:
    out = tmp_path / f"w{workers}" / "gains.yaml"
    rc = cli.main(["tune", "ch3-circle-gust", "--controller", "bsmc", "--observer", "ndo",
                   "--sensing", "ideal", "--rate", "100", "--duration", "6", "--seeds", "1",
                   "--trials", "3", "--batch", "3", "--workers", str(workers),
                   "--out", str(out), "--report-seeds", "1" if report else "0",
                   "--report-duration", "6", "--json"])
    assert rc == 0
    summary: dict[str, Any] = json.loads(capsys.readouterr().out)
    return summary


def test_tune_cli_writes_loadable_gains_a_report_and_a_plot_the_same_for_1_and_2_workers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s1 = _tune(tmp_path, 1, capsys)
    s2 = _tune(tmp_path, 2, capsys, report=False)
    assert s1["best_params"] == s2["best_params"]
    assert s1["best_cost"] == s2["best_cost"]
    assert s1["trials"] == 3 and s1["best_cost"] <= s1["baseline_cost"]
    g = load_gains(s1["gains"])
    space = SearchSpace("bsmc", "ndo")
    assert g == space.to_gains(s1["best_params"], load_gains("thesis"))
    text = Path(s1["gains"]).read_text()
    assert text.startswith("# offboard tune ch3-circle-gust") and "kdo" not in text
    d = tmp_path / "w1"
    assert (d / "gains.progress.png").read_bytes()[:4] == b"\x89PNG"
    md = (d / "gains.report.md").read_text()
    assert "| ch3-circle-gust | thesis |" in md and "| ch3-circle-gust | tuned |" in md
    rep = s1["report"]["ch3-circle-gust"]
    assert rep["thesis"]["n"] == 1 and "reduction" in rep
    # run again: the study is complete, nothing new is simulated
    s3 = _tune(tmp_path, 1, capsys, report=False)
    assert s3["new_trials"] == 0 and s3["best_params"] == s1["best_params"]


def test_make_executor_picks_serial_pool_or_refuses() -> None:
    assert isinstance(make_executor(1), SerialExecutor)
    pool = make_executor(2)
    try:
        assert isinstance(pool, ProcessExecutor)
        assert pool.map(toy_worker, []) == []
    finally:
        pool.close()
    with pytest.raises(ValueError, match="workers"):
        make_executor(0)


def _tuned_files() -> list[Path]:
    files = sorted((REPO / "mission_configs" / "gains").glob("*.yaml"))
    return [f for f in files if f.stem != "thesis"]


def test_tuned_gains_files_load_and_keep_the_structure() -> None:
    for f in _tuned_files():
        g = load_gains(f)
        pos, att = g.controller.position, g.controller.attitude
        assert all(k > 0 for k in (*pos.k1, *pos.k2, *att.k1, *att.k2, *att.a))
        assert all(a - b == pytest.approx(2.0) for a, b in zip(pos.k1, pos.k2))
        assert g.observer.ndo.l_p > 0 and g.observer.ndo.l_theta > 0


def test_tuned_gains_files_are_read_by_offboard_sim_and_the_run_config(
        capsys: pytest.CaptureFixture[str]) -> None:
    import yaml

    from offboard.config.service import service_from_mapping

    files = _tuned_files()
    assert files, "no tuned gains file in mission_configs/gains"
    flight = REPO / "mission_configs" / "flight" / "sitl.yaml"
    for f in files:
        rc = cli.main(["sim", "ch3-circle-gust", "--gains", str(f), "--rate", "100",
                       "--duration", "6", "--json"])
        assert rc == 0
        m = json.loads(capsys.readouterr().out)
        assert m["diverged"] is False and m["pos_rms_m"]["norm"] < 0.2
        cfg = yaml.safe_load(flight.read_text())
        cfg["gains"] = f"../gains/{f.name}"
        svc = service_from_mapping(cfg, flight)
        assert svc.gains == load_gains(f)
