"""offboard sweep: seeded draws, the success rule, percentiles, the CLI, 1 vs 2 workers."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from offboard.app import cli
from offboard.config.gains import load_gains
from offboard.tune.evaluate import build_scenario, run_task
from offboard.tune.space import SearchSpace
from offboard.tune.sweep import (
    BIAS_MAX_M_S2,
    RANGES,
    SWEEP_SEED0,
    SweepSettings,
    draw,
    sample_task,
    success,
    summarise,
)


def _settings(**kw: Any) -> SweepSettings:
    return SweepSettings("ch3-circle-gust", "bsmc", "ndo", load_gains("thesis"),
                         rate_hz=100.0, duration_s=6.0, **kw)


def test_draws_are_seeded_per_sample_and_inside_their_ranges() -> None:
    a = [draw(0, i) for i in range(50)]
    assert a == [draw(0, i) for i in range(50)]
    assert draw(1, 3) != draw(0, 3)
    for u in a:
        for k, (lo, hi) in RANGES.items():
            assert lo <= u[k] <= hi
        assert all(abs(b) <= BIAS_MAX_M_S2 for b in u["imu_bias_m_s2"])
    lat = [u["latency_s"] for u in a]
    assert min(lat) < 0.015 and max(lat) > 0.045  # spread over 0-60 ms


def test_a_sample_task_applies_every_uncertainty_to_the_scenario() -> None:
    s = _settings()
    t = sample_task(s, 5)
    u = draw(0, 5)
    sc = build_scenario(t)
    assert t.seed == SWEEP_SEED0 + 5
    assert sc.model_error.mass_scale == u["mass_scale"]
    assert sc.model_error.inertia_scale == u["inertia_scale"]
    assert sc.model_error.thrust_scale == u["thrust_scale"]
    assert sc.sensing.kind == "noisy" and sc.sensing.latency_s == u["latency_s"]
    assert sc.sensing.pos_sigma_m == pytest.approx(0.01 * u["noise_scale"])
    assert sc.sensing.accel_bias_m_s2 == tuple(u["imu_bias_m_s2"])
    # the disturbance is the gust scaled in amplitude and time
    base = build_scenario(replace(t, dist_scale=1.0, dist_time_scale=1.0))
    d0 = base.build_disturbance(1).at(0.7)[0][0]
    d1 = sc.build_disturbance(1).at(0.7 / u["gust_time_scale"])[0][0]
    assert d1 == pytest.approx(u["gust_scale"] * d0)


def _fig(**kw: Any) -> dict[str, Any]:
    r: dict[str, Any] = {"diverged": False, "geofence_ok": True, "saturation_fraction": 0.0,
                         "pos_rms_norm": 0.05, "pos_max_norm": 0.1, "saturation_ticks": 0,
                         "feasibility_violations": 0, "tag": {"sample": 0}}
    r.update(kw)
    return r


def test_success_needs_no_divergence_no_geofence_breach_and_no_saturation() -> None:
    assert success(_fig()) == (True, "ok")
    assert success(_fig(diverged=True, geofence_ok=False)) == (False, "diverged")
    assert success(_fig(geofence_ok=False)) == (False, "geofence")
    assert success(_fig(saturation_fraction=0.02)) == (False, "saturation")  # > 1 %
    assert success(_fig(saturation_fraction=0.005)) == (True, "ok")
    assert success(_fig(saturation_fraction=1e-5), max_saturation=0.0) == (False, "saturation")
    rs = [_fig(pos_rms_norm=0.01 * (i + 1), tag={"sample": i}) for i in range(100)]
    rs[0] = _fig(saturation_fraction=0.1, tag={"sample": 0})
    s = summarise(_settings(), rs, wall_s=2.0)
    assert s["success_rate"] == pytest.approx(0.99)
    assert s["outcomes"] == {"ok": 99, "saturation": 1}
    assert s["pos_rms_norm_m"]["p50"] == pytest.approx(0.505, abs=1e-9)
    assert s["pos_rms_norm_m"]["p99"] > s["pos_rms_norm_m"]["p95"] > s["pos_rms_norm_m"]["p50"]
    assert s["samples_per_s"] == 50.0


def _sweep(capsys: pytest.CaptureFixture[str], workers: int, tmp: Path) -> dict[str, Any]:
    png = tmp / f"sweep{workers}.png"
    rc = cli.main(["sweep", "ch3-circle-gust", "--gains", "thesis", "--samples", "4",
                   "--duration", "6", "--rate", "100", "--workers", str(workers), "--json",
                   "--plot", str(png)])
    assert rc == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    return out


def test_sweep_cli_gives_the_same_samples_on_1_and_2_workers(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    one = _sweep(capsys, 1, tmp_path)
    two = _sweep(capsys, 2, tmp_path)
    assert one["samples_n"] == 4 and len(one["samples"]) == 4
    assert one["samples"] == two["samples"]
    assert one["success_rate"] == two["success_rate"]
    assert set(one["pos_rms_norm_m"]) == {"p50", "p95", "p99"}
    assert [s["sample"] for s in one["samples"]] == [0, 1, 2, 3]


def test_sweep_cli_prints_the_success_rate_and_percentiles(
        capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["sweep", "ch3-circle-gust", "--samples", "1", "--duration", "6",
                   "--rate", "100", "--sensing", "ideal", "--workers", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "success rate" in text and "p95" in text and "1 samples" in text


def test_a_diverging_sample_is_reported_without_numpy_warnings() -> None:
    # the fourth pass's tuned gains, rounded: sample 119 of the Kinect sweep diverges with them
    # (its state overflows on the way; the run used to print numpy's warnings 18 times)
    space = SearchSpace("bsmc", "ndo")
    point = {"pos.k2.x": 0.01626, "pos.k2.y": 0.01238, "pos.k2.z": 0.20401, "att.k2": 10.84243,
             "att.a": 4.11125, "att.k2.yaw": 1.26523, "att.a.yaw": 0.12482,
             "att.varsigma": 0.02655, "att.filter_rad_s": 30.50607, "att.ff_acc": 0.68168,
             "ndo.l_p": 35.92816, "ndo.l_theta": 13.06265}
    s = SweepSettings("ch3-circle-gust", "bsmc", "ndo", space.to_gains(point, load_gains("thesis")),
                      sensing="kinect", rate_hz=100.0, duration_s=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = run_task(sample_task(s, 119))
    assert r["diverged"] and r["cost"] == 100.0
    assert success(r) == (False, "diverged")
