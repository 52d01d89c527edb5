"""Motor and propeller curves from dynamometer CSVs (eq. 2.37, 2.38, f = b w^2)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from offboard.app.cli import main
from offboard.app.cmd_identify import read_bench_csv
from offboard.core.ident import motor as mo

THESIS = np.array(mo.THESIS_PWM_COEFFS)


def write_bench(path: Path, noise: float, seed: int, repeat: int = 5,
                header: list[str] | None = None,
                edit: dict[tuple[int, int], str] | None = None) -> Path:
    rng = np.random.default_rng(seed)
    pwm = np.repeat(np.arange(1000.0, 2001.0, 25.0), repeat)
    hdr, rows = mo.sample_bench(rng, pwm, noise=noise)
    cells = [[f"{v:.7g}" for v in r] for r in rows]
    for (i, j), v in (edit or {}).items():
        cells[i][j] = v
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header or hdr)
        w.writerows(cells)
    return path


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["identify", "motor", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("seed", range(5))
def test_acceptance_2pct_noise_recovers_pwm_coefficients_and_slope_within_3pct(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], seed: int) -> None:
    csv_path = write_bench(tmp_path / "bench.csv", noise=0.02, seed=seed)
    rep = run_json(capsys, str(csv_path))
    a = np.array([rep["pwm_coeffs"][k] for k in ("a2", "a1", "a0")])
    assert np.all(np.abs(a / THESIS - 1) < 0.03), a / THESIS - 1
    assert abs(rep["k_tau_n_per_nm"] / mo.THESIS_K_TAU - 1) < 0.03
    assert abs(rep["drag_ratio_m"] * mo.THESIS_K_TAU - 1) < 0.03
    assert abs(rep["thrust_factor"] / 1.4e-5 - 1) < 0.03


def test_thesis_coefficients_recovered_from_its_own_curves(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rep = run_json(capsys, str(write_bench(tmp_path / "b.csv", noise=0.0, seed=0)))
    a = np.array([rep["pwm_coeffs"][k] for k in ("a2", "a1", "a0")])
    np.testing.assert_allclose(a, THESIS, rtol=2e-5)
    assert rep["k_tau_n_per_nm"] == pytest.approx(72.17, rel=1e-5)
    assert rep["f0_n"] == pytest.approx(-0.047, abs=1e-5)
    assert rep["thrust_factor"] == pytest.approx(1.4e-5, rel=1e-5)
    # the idle rows (PWM below 1036.3 us: no thrust) and the 2000 us rows are left out, by line
    reasons = {e["reason"].split(":")[-1].strip() for e in rep["excluded"]}
    assert "saturated" in reasons and "motor idle" in reasons


def test_writes_the_vehicle_file_with_provenance(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "veh.yaml"
    csv_path = write_bench(tmp_path / "b.csv", noise=0.02, seed=1)
    rep = run_json(capsys, str(csv_path), "--write", str(out), "--plot", str(tmp_path / "fig"))
    import yaml

    doc = yaml.safe_load(out.read_text())
    assert doc["schema"] == "offboard.vehicle/1"
    assert doc["motor"]["a2"]["value"] == pytest.approx(rep["pwm_coeffs"]["a2"], rel=1e-6)
    assert "offboard identify motor" in doc["motor"]["a2"]["source"]
    assert doc["drag_ratio_m"]["value"] == pytest.approx(rep["drag_ratio_m"], rel=1e-5)
    png = Path(rep["plot"])
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_thrust_in_newtons_or_kgf_gives_the_same_fit(tmp_path: Path) -> None:
    a = write_bench(tmp_path / "kgf.csv", noise=0.01, seed=2)
    rows = list(csv.reader(a.open(encoding="utf-8")))
    rows[0][3] = "Thrust (N)"
    for r in rows[1:]:
        r[3] = repr(float(r[3]) * mo.G0)
    b = tmp_path / "n.csv"
    with b.open("w", encoding="utf-8", newline="") as fh:
        csv.writer(fh).writerows(rows)
    fa, fb = mo.fit_motor(read_bench_csv(a)), mo.fit_motor(read_bench_csv(b))
    np.testing.assert_allclose(fa.a, fb.a, rtol=1e-6)


def test_a_cell_that_is_not_a_number_names_line_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write_bench(tmp_path / "b.csv", noise=0.0, seed=0, edit={(40, 3): "1.2kg"})
    assert main(["identify", "motor", str(p)]) == 2
    err = capsys.readouterr().err
    assert "line 42" in err and "'Thrust (kgf)'" in err and "'1.2kg' is not a number" in err


def test_a_short_row_names_its_line(tmp_path: Path) -> None:
    p = write_bench(tmp_path / "b.csv", noise=0.0, seed=0)
    lines = p.read_text(encoding="utf-8").splitlines()
    lines[10] = ",".join(lines[10].split(",")[:5])
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(mo.BenchDataError, match=r"line 11: 5 cells, the header has 8"):
        read_bench_csv(p)


def test_unknown_unit_and_missing_column_name_the_header(tmp_path: Path) -> None:
    hdr = ["Time (s)", "ESC signal (µs)", "Torque (N·m)", "Thrust (stone)", "Voltage (V)",
           "Current (A)", "Motor Electrical Speed (RPM)", "Electrical Power (W)"]
    p = write_bench(tmp_path / "u.csv", noise=0.0, seed=0, header=hdr)
    with pytest.raises(mo.BenchDataError, match=r"column 'Thrust \(stone\)': unknown thrust unit"):
        read_bench_csv(p)
    hdr[1] = "Signal (us)"
    p = write_bench(tmp_path / "m.csv", noise=0.0, seed=0, header=hdr)
    with pytest.raises(mo.BenchDataError, match="header: no pwm column"):
        read_bench_csv(p)


def test_nan_and_saturated_rows_are_left_out_by_line_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write_bench(tmp_path / "b.csv", noise=0.0, seed=0,
                    edit={(60, 2): "NaN", (70, 3): "", (80, 3): "5.0", (90, 5): "45"})
    rep = run_json(capsys, str(p))
    got = {(e["line"], e["column"]): e["reason"] for e in rep["excluded"]}
    assert got[(62, "Torque (N·m)")] == "empty or NaN"
    assert got[(72, "Thrust (kgf)")] == "empty or NaN"
    assert "load cell's limit" in got[(82, "Thrust (kgf)")]
    assert "rated limit" in got[(92, "Current (A)")]
    a = np.array([rep["pwm_coeffs"][k] for k in ("a2", "a1", "a0")])
    np.testing.assert_allclose(a, THESIS, rtol=2e-5)  # the bad rows did not touch the fit
    assert main(["identify", "motor", str(p), "--strict"]) == 2
    assert "line" in capsys.readouterr().err


def test_pwm_in_the_wrong_unit_is_flagged(tmp_path: Path) -> None:
    p = write_bench(tmp_path / "b.csv", noise=0.0, seed=0, edit={(100, 1): "1.5"})
    data = read_bench_csv(p)
    bad = [e for e in data.excluded if e.line == 102]
    assert bad and bad[0].column == "ESC signal (µs)" and "wrong unit" in bad[0].reason


def test_negative_torque_column_is_flipped_with_a_note(tmp_path: Path) -> None:
    p = write_bench(tmp_path / "b.csv", noise=0.0, seed=0)
    rows = list(csv.reader(p.open(encoding="utf-8")))
    for r in rows[1:]:
        r[2] = repr(-float(r[2]))
    with p.open("w", encoding="utf-8", newline="") as fh:
        csv.writer(fh).writerows(rows)
    data = read_bench_csv(p)
    assert any("sign flipped" in n for n in data.notes)
    assert mo.fit_motor(data).k_tau_n_per_nm == pytest.approx(72.17, rel=1e-5)


def test_synth_bench_command_writes_a_fittable_csv(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.csv"
    assert main(["identify", "synth-bench", str(out), "--noise", "0.02", "--seed", "4"]) == 0
    capsys.readouterr()
    rep = run_json(capsys, str(out))
    assert abs(rep["pwm_coeffs"]["a2"] / THESIS[0] - 1) < 0.03


def test_semicolon_export_with_decimal_commas_and_cp1252_reads_the_same(tmp_path: Path) -> None:
    a = write_bench(tmp_path / "a.csv", noise=0.01, seed=5)
    rows = list(csv.reader(a.open(encoding="utf-8")))
    text = "\n".join(";".join(c.replace(".", ",") for c in r) for r in rows) + "\n"
    b = tmp_path / "b.csv"
    b.write_bytes(text.encode("cp1252"))  # the µ of "ESC signal (µs)" as one cp1252 byte
    fa, fb = mo.fit_motor(read_bench_csv(a)), mo.fit_motor(read_bench_csv(b))
    np.testing.assert_allclose(fa.a, fb.a, rtol=1e-9)


def test_a_value_in_the_wrong_unit_is_named_as_such(tmp_path: Path) -> None:
    # 850 gf typed into the kgf column: far beyond the 5 kgf load cell
    p = write_bench(tmp_path / "b.csv", noise=0.0, seed=0, edit={(120, 3): "850"})
    bad = [e for e in read_bench_csv(p).excluded if e.line == 122]
    assert bad and bad[0].column == "Thrust (kgf)" and "wrong unit" in bad[0].reason
