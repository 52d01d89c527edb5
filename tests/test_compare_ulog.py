"""``offboard compare`` on the shipped pairs (our flight log + PX4's ULog of the same flight).

Each measurement is checked against a computation that does not go through the compare code:
the GCS-link logger (``*.truth.jsonl.xz``) recorded EKF2's LOCAL_POSITION_NED on our own clock,
and PX4's ``vehicle_attitude_setpoint`` holds our commanded attitude, so each logged PX4 setpoint
can be matched by value to the tick that sent it.
"""

from __future__ import annotations

import json
import lzma
from pathlib import Path

import numpy as np
import pytest

from offboard.app import cli
from offboard.app.compare import data as cd
from offboard.core.ident import align

DATA = Path(__file__).parent / "data" / "px4-sih"
PAIRS = ("service-nogust", "service-gust")


@pytest.fixture(scope="module", params=PAIRS)
def pair(request: pytest.FixtureRequest) -> tuple[str, cd.Ours, cd.Px4, dict]:
    name = request.param
    ours, px4 = cd.load(DATA / f"{name}.flightlog.jsonl.xz", DATA / f"{name}.ulg.xz")
    return name, ours, px4, cd.measure(ours, px4, 0.5)


def _logger_ekf2(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, tb, p = [], [], []
    with lzma.open(DATA / f"{name}.truth.jsonl.xz", "rt") as f:
        for line in f:
            r = json.loads(line)
            if r.get("k") == "est":
                t.append(r["t"])
                tb.append(r["tb"])
                p.append([r["p"][1], r["p"][0], -r["p"][2]])  # NED -> lab
    o = np.argsort(t)
    return np.asarray(t)[o], np.asarray(tb)[o], np.asarray(p)[o]


def _ticks(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, p, e = [], [], []
    with lzma.open(DATA / f"{name}.flightlog.jsonl.xz", "rt") as f:
        for line in f:
            r = json.loads(line)
            if r.get("type") == "tick" and r.get("state") and r.get("cmd"):
                t.append(r["t"])
                p.append(r["state"]["p_L"])
                e.append(r["cmd"]["euler_r"])
    return np.asarray(t), np.asarray(p), np.asarray(e)


def test_the_clock_map_agrees_with_the_gcs_logger(pair) -> None:
    name, ours, _, rep = pair
    t, tb, _ = _logger_ekf2(name)
    tt, _, _ = _ticks(name)
    span = (t >= tt[0]) & (t <= tt[-1])  # the map is fitted, and used, over the ticks
    t, tb = t[span], tb[span]
    # the logger saw PX4's boot time of each message on our clock: its offset bounds ours by the
    # one-way latency of the GCS link (on loopback: a few ms, plus the 1 ms of time_boot_ms)
    pred = ours.clock.to_px4(t)
    lag = np.median(pred - tb)
    assert -0.02 < lag < 0.02, lag
    assert rep["clock"]["spread_s"] < 0.01


def test_setpoint_delay_matches_value_matching_and_is_physical(pair) -> None:
    name, ours, px4, rep = pair
    d = rep["setpoint_to_px4_setpoint"]
    # physical: PX4 cannot publish a setpoint before it was sent, nor hold it for 5 ticks
    assert -0.005 <= d["delay_s"] <= 0.05, d
    assert d["rms_rad"] <= d["rms_at_zero_rad"] + 1e-12
    # independent: each PX4 setpoint (in flight) is one of our commands; find which by value
    _, _, e = _ticks(name)
    t_ours = ours.t
    sel = np.flatnonzero(np.abs(px4.sp_euler[:, 0]) > 0.01)
    lags = []
    for k in sel:
        dist = np.abs(e[:, 0] - px4.sp_euler[k, 0]) + np.abs(e[:, 1] - px4.sp_euler[k, 1])
        j = int(np.argmin(dist))
        if dist[j] < 1e-5 and j < t_ours.size:
            lags.append(px4.sp_t[k] - t_ours[j])
    assert len(lags) > 20
    # within one lockstep step of SIH (4 ms) plus a millisecond of the search grid
    assert abs(float(np.median(lags)) - d["delay_s"]) < 0.005, (np.median(lags), d)


def test_estimate_vs_ekf2_rms_matches_the_gcs_logger(pair) -> None:
    name, _, _, rep = pair
    t, _, p_ekf = _logger_ekf2(name)
    tt, p, _ = _ticks(name)
    # on our own clock, no alignment: our estimate against EKF2 as the logger received it
    _, rms, _ = align.rms_error(tt, p, t, p_ekf)
    got = rep["estimate_vs_ekf2"]["rms_m"]
    assert abs(got - rms) < 0.3 * rms + 0.003, (got, rms)
    assert got < 0.1  # camera: px4 flies on EKF2's position: the two cannot be far apart


def test_cli_json_png_and_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.reader import make_reader

    name = "service-gust"
    rc = cli.main(["compare", str(DATA / f"{name}.flightlog.jsonl.xz"),
                   str(DATA / f"{name}.ulg.xz"), "--json", "--plot", str(tmp_path),
                   "--mcap", str(tmp_path / "c.mcap")])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert "delay_s" in rep["setpoint_to_px4_setpoint"]
    assert any("AUTO_LAND" in x["mode"] for x in rep["timeline"]["px4"])
    assert (tmp_path / "compare.png").read_bytes()[:4] == b"\x89PNG"
    with (tmp_path / "c.mcap").open("rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/offboard/ours/state", "/offboard/px4/state", "/offboard/px4/setpoint",
            "/offboard/truth/state", "/offboard/ours/pose"} <= topics


def test_bad_max_delay_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["compare", "a.jsonl", "b.ulg", "--max-delay", "inf"]) == 2
    assert "--max-delay" in capsys.readouterr().err


def test_missing_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["compare", str(tmp_path / "no.jsonl"), str(tmp_path / "no.ulg")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no.jsonl" in err[0]


def test_a_flight_log_that_is_not_xz_is_one_line(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "f.flightlog.jsonl.xz"
    bad.write_bytes(b"plain text, not xz")
    assert cli.main(["compare", str(bad), str(DATA / "service-gust.ulg.xz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an xz file" in err[0]
