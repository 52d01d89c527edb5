"""offboard tables: the thesis' values, the rows, the JSON document, the CLI and the figures."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from offboard.app.cli import main
from offboard.sim import tables


def test_thesis_values_are_the_printed_ones() -> None:
    assert tables.thesis_value("5.1", "dz", "ndo") == (7.266, 0.112)
    assert tables.thesis_value("5.1", "dyaw", "kdo") == (0.0, 1.955e-4)
    assert tables.thesis_value("5.2", "dz", "sto") == (3.075, 0.551)
    assert tables.thesis_value("5.3", "dpitch", "ndo") == (46.565, 0.045)
    assert tables.thesis_value("5.4", "dy", "sto") == (5.293, 0.669)
    assert tables.thesis_value("5.4", "dz", "none") is None
    for number in ("5.1", "5.2", "5.3", "5.4"):
        for ch in tables.CHANNELS:
            for obs in tables.OBSERVERS:
                assert tables.thesis_value(number, ch, obs) is not None


def _fake_run(spec: tables.TableSpec, obs: str, err: float) -> tables.TableRun:
    figs = {
        ch: {
            "convergence_s": 0.1 * i,
            "max_abs_after_5s": err * (i + 1),
            "max_abs_after_convergence": 2 * err,
        }
        for i, ch in enumerate(tables.CHANNELS)
    }
    t = np.linspace(0.0, 10.0, 201)
    d = np.sin(t)[:, None] * np.ones((1, 6))
    return tables.TableRun(
        spec,
        obs,
        {"observer_error": figs, "pos_max_m": {"norm": 0.01}},
        t=t,
        d_true=d,
        d_hat=d + err,
    )


def test_the_document_has_24_rows_per_observer_with_the_thesis_beside() -> None:
    runs = [_fake_run(spec, o, 1e-3) for spec in tables.TABLES for o in tables.OBSERVERS]
    doc = tables.tables_json(runs, 1000.0, "ideal")
    assert doc["rows_per_observer"] == {"ndo": 24, "sto": 24, "kdo": 24}
    assert [t["table"] for t in doc["tables"]] == ["5.1", "5.2", "5.3", "5.4"]
    row = next(
        r for r in doc["tables"][0]["rows"] if r["observer"] == "ndo" and r["channel"] == "dz"
    )
    assert row["thesis_convergence_s"] == 7.266 and row["thesis_max_error"] == 0.112
    assert row["max_abs_after_5s"] == pytest.approx(3e-3)
    text = tables.tables_text(doc)
    assert "Table 5.4: Constant" in text and "7.266/0.11" in text


def test_the_worst_component_is_plotted_for_each_observer(tmp_path: Path) -> None:
    runs = [_fake_run(tables.TABLES[0], o, e) for o, e in zip(tables.OBSERVERS, (1e-1, 1e-2, 1e-4))]
    assert tables.worst_channel(runs[0]) == len(tables.CHANNELS) - 1
    paths = tables.plot_worst(runs, tmp_path)
    assert [p.name for p in paths] == [
        "table5_1_ndo_dyaw.png",
        "table5_1_sto_dyaw.png",
        "table5_1_kdo_dyaw.png",
    ]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_offboard_tables_json_runs_the_simulator_for_each_table_and_observer() -> None:
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(
            [
                "tables",
                "--json",
                "--observers",
                "kdo,ndo",
                "--tables",
                "5.3,5.4",
                "--duration",
                "0.4",
                "--rate",
                "1000",
                "--no-plot",
            ]
        )
    assert code == 0
    doc = json.loads(out.getvalue())
    assert doc["rows_per_observer"] == {"kdo": 12, "ndo": 12}
    assert doc["rate_hz"] == 1000.0
    kdo_rows = [r for t in doc["tables"] for r in t["rows"] if r["observer"] == "kdo"]
    # deadbeat: one window (0.1 s) after the start the KDO is inside +-0.1 for good
    assert all(r["convergence_s"] is not None and r["convergence_s"] <= 0.12 for r in kdo_rows)


def test_unknown_observer_or_table_is_refused() -> None:
    assert main(["tables", "--observers", "kalman", "--no-plot"]) == 2
    assert main(["tables", "--tables", "6.1", "--no-plot"]) == 2


def test_noise_replay_gives_bounded_kdo_errors_on_a_clean_flight() -> None:
    from dataclasses import replace

    from offboard.config.scenario import load_scenario
    from offboard.sim import closed_loop

    sc = load_scenario("ch5-path-chaotic1")
    clean = closed_loop.run(sc, controller="smc", observer="kdo", duration_s=6.0, observer_d0=0.45)
    kdo = replace(sc.gains.observer.kdo, window_s=1.0)
    g = replace(sc.gains, observer=replace(sc.gains.observer, kdo=kdo))
    figs = tables.replay_kdo(clean.series, g, sc.vehicle, 30.0, 0.01, 0.002, seed=3)
    assert set(figs) == set(tables.CHANNELS)
    m5 = {ch: figs[ch]["max_abs_after_5s"] for ch in tables.CHANNELS}
    assert all(v is not None and np.isfinite(v) for v in m5.values())
    # 2 mrad angles at 1 kHz through a 1 s window: about 0.05 rad/s^2 (noise gain 6 per rad)
    assert max(m5["droll"], m5["dpitch"], m5["dyaw"]) < 0.2
    # 1 cm fixes at 30 Hz: the position channels are much noisier than the attitude ones
    assert min(m5["dx"], m5["dy"], m5["dz"]) > max(m5["droll"], m5["dpitch"], m5["dyaw"])
