"""``offboard identify motor|synth-bench``: the motor curve from a dynamometer table."""

from __future__ import annotations

import argparse
import csv
import io
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.cmd_identify.common import emit, load_vehicle_file, maybe_write
from offboard.core import model
from offboard.core.ident import motor as mo
from offboard.core.types import MotorCurve, VehicleParams

# --- motor -----------------------------------------------------------------------------------


def read_bench_csv(path: Path, limits: mo.BenchLimits | None = None) -> mo.BenchData:
    """Read an RCbenchmark CSV export (comma, semicolon or tab separated; UTF-8 or cp1252)."""
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("cp1252")
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise mo.BenchDataError(f"{path}: empty file")
    first = lines[0]
    delim = max((",", ";", "\t"), key=first.count)
    rows = list(csv.reader(io.StringIO(text), delimiter=delim))
    try:
        return mo.parse_bench_table(rows[0], rows[1:], first_line=2, limits=limits)
    except mo.BenchDataError as exc:
        raise mo.BenchDataError(f"{path}: {exc}") from exc


def _fit_text(path: Path, data: mo.BenchData, fit: mo.MotorFit, old: MotorCurve) -> list[str]:
    text = [
        f"dynamometer table {path}: {fit.n_rows} rows used, {len(data.excluded)} left out",
        "  PWM_us = a2 f^2 + a1 f + a0 (eq. 2.37, f per motor in N):",
    ]
    for name, v, se, ref in zip(("a2", "a1", "a0"), fit.a, fit.a_se, (old.a2, old.a1, old.a0)):
        text.append(
            f"    {name} = {v:10.4f} +- {se:.3g}   (vehicle file {ref:g}: "
            f"{100.0 * (v / ref - 1.0):+.2f} %)"
        )
    text.append(
        f"    residuals: PWM rms {fit.rms(fit.pwm_residual_us):.2f} us, "
        f"force rms {fit.rms(fit.force_residual_n):.4f} N"
    )
    return text


def _fit_report(path: Path, data: mo.BenchData, fit: mo.MotorFit) -> dict[str, Any]:
    a2, a1, a0 = fit.a
    return {
        "input": str(path),
        "rows_used": fit.n_rows,
        "excluded": [
            {"line": e.line, "column": e.column, "reason": e.reason} for e in data.excluded
        ],
        "notes": list(data.notes) + list(fit.notes),
        "columns": data.columns,
        "pwm_coeffs": {"a2": a2, "a1": a1, "a0": a0},
        "pwm_coeffs_se": {"a2": fit.a_se[0], "a1": fit.a_se[1], "a0": fit.a_se[2]},
        "pwm_residual_rms_us": fit.rms(fit.pwm_residual_us),
        "force_residual_rms_n": fit.rms(fit.force_residual_n),
    }


def _rotor_fits(
    fit: mo.MotorFit,
    params: VehicleParams,
    prov: dict[str, str],
    src: str,
    text: list[str],
    report: dict[str, Any],
) -> VehicleParams:
    """eq. 2.38 (f = k tau + f0, c = 1/k) and f = b w^2 when the table has the columns."""
    if fit.k_tau_n_per_nm is not None:
        text.append(
            f"  f = k tau + f0 (eq. 2.38): k = {fit.k_tau_n_per_nm:.3f} +- "
            f"{fit.k_tau_se:.2g} N/(N m), f0 = {fit.f0_n:.4f} +- {fit.f0_se:.2g} N, "
            f"residual rms {fit.rms(fit.tau_residual_n):.4f} N"
        )
        report.update(
            k_tau_n_per_nm=fit.k_tau_n_per_nm,
            k_tau_se=fit.k_tau_se,
            f0_n=fit.f0_n,
            f0_se_n=fit.f0_se,
            tau_residual_rms_n=fit.rms(fit.tau_residual_n),
        )
    if fit.drag_ratio_m is not None:
        text.append(
            f"  drag ratio c = 1/k = {fit.drag_ratio_m:.6f} +- {fit.drag_ratio_se_m:.2g} m"
            f" (vehicle file {params.drag_ratio_m:.6f})"
        )
        report.update(drag_ratio_m=fit.drag_ratio_m, drag_ratio_se_m=fit.drag_ratio_se_m)
        prov["drag_ratio_m"] = f"{src}: 1/k of eq. 2.38"
        params = replace(params, drag_ratio_m=fit.drag_ratio_m)
    if fit.thrust_factor is None:
        text.append("  thrust factor b: no usable speed column, vehicle file value kept")
        return params
    w_h = math.sqrt(params.hover_thrust_n / 4.0 / fit.thrust_factor)
    text.append(
        f"  thrust factor b = {fit.thrust_factor:.4g} +- {fit.thrust_factor_se:.2g}"
        f" N s^2/rad^2 (hover near {w_h:.0f} rad/s), residual rms "
        f"{fit.rms(fit.speed_residual_n):.4f} N"
    )
    report.update(
        thrust_factor=fit.thrust_factor,
        thrust_factor_se=fit.thrust_factor_se,
        hover_speed_rad_s=w_h,
    )
    prov["thrust_factor"] = f"{src}: f = b w^2 through the origin"
    return replace(params, thrust_factor=fit.thrust_factor)


def _left_out(data: mo.BenchData, fit: mo.MotorFit) -> list[str]:
    text = [f"  left out: {e}" for e in data.excluded[:12]]
    if len(data.excluded) > 12:
        text.append(f"  ... and {len(data.excluded) - 12} more rows left out")
    return text + [f"  note: {nt}" for nt in (*data.notes, *fit.notes)]


def motor(args: argparse.Namespace) -> int:
    path = Path(args.input)
    data = read_bench_csv(path, mo.BenchLimits(pwm_max_us=args.pwm_max))
    if args.strict and data.excluded:
        raise mo.BenchDataError(f"{path}: {data.excluded[0]} ({len(data.excluded)} bad rows)")
    fit = mo.fit_motor(data, relative_weights=not args.unweighted)
    params, prov, _ = load_vehicle_file(args.vehicle)
    text = _fit_text(path, data, fit, params.motor)
    report = _fit_report(path, data, fit)
    src = f"offboard identify motor {path.as_posix()} ({fit.n_rows} rows)"
    a2, a1, a0 = fit.a
    new_motor = replace(params.motor, a2=a2, a1=a1, a0=a0)
    for k in ("a2", "a1", "a0"):
        prov[f"motor.{k}"] = f"{src}: eq. 2.37 fit, force-error least squares"
    params = _rotor_fits(fit, replace(params, motor=new_motor), prov, src, text, report)
    f_max = model.force_from_pwm(new_motor, new_motor.pwm_max_us)
    text.append(
        f"  max force per rotor at {new_motor.pwm_max_us:g} us: {f_max:.2f} N; hover "
        f"thrust_norm {model.thrust_norm_from_force(params, params.hover_thrust_n):.3f}"
    )
    report["max_rotor_force_n"] = f_max
    text.extend(_left_out(data, fit))
    if args.plot:
        png = _plot_motor(Path(args.plot), data, fit)
        report["plot"] = str(png)
        text.append(f"  plot: {png}")
    maybe_write(args, params, prov, report)
    emit(args, report, text)
    return 0


def _panel(
    top: Any, bottom: Any, x: np.ndarray, f: np.ndarray, grid: np.ndarray, fitted: np.ndarray,
    label: str, residual: np.ndarray, xlabel: str,
) -> None:
    """One column of the figure: f against x with the fit above, the residual below."""
    top.plot(x, f, ".", ms=3)
    top.plot(grid, fitted, "-", label=label)
    top.set_ylabel("f (N)")
    bottom.plot(x, residual, ".", ms=3)
    bottom.set_xlabel(xlabel)
    bottom.set_ylabel("f residual (N)")


def _plot_motor(out: Path, data: mo.BenchData, fit: mo.MotorFit) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(
        2, 3, figsize=(13, 7), sharex="col", gridspec_kw={"height_ratios": [3, 1]}
    )
    f = data.force_n
    fg = np.linspace(0.0, float(f.max()), 200)
    ax[0, 0].plot(f, data.pwm_us, ".", ms=3, label="bench")
    ax[0, 0].plot(
        fg,
        mo.pwm_of_force(np.asarray(fit.a), fg),
        "-",
        label="fit: {:.3f} f² + {:.2f} f + {:.1f}".format(*fit.a),
    )
    ax[0, 0].plot(
        fg,
        mo.pwm_of_force(np.asarray(mo.THESIS_PWM_COEFFS), fg),
        "--",
        lw=1,
        label="eq. 2.37 (thesis)",
    )
    ax[0, 0].set_ylabel("PWM (µs)")
    ax[0, 0].legend(fontsize=8)
    ax[1, 0].plot(f, fit.pwm_residual_us, ".", ms=3)
    ax[1, 0].set_xlabel("force per motor f (N)")
    ax[1, 0].set_ylabel("PWM residual (µs)")
    if (
        data.torque_nm is not None
        and fit.k_tau_n_per_nm is not None
        and fit.f0_n is not None
        and fit.tau_residual_n is not None
    ):
        tau = data.torque_nm
        tg = np.linspace(0.0, float(tau.max()), 50)
        label = f"fit: f = {fit.k_tau_n_per_nm:.2f} τ {fit.f0_n:+.3f}"
        fitted = fit.k_tau_n_per_nm * tg + fit.f0_n
        _panel(ax[0, 1], ax[1, 1], tau, f, tg, fitted, label, fit.tau_residual_n, "torque τ (N m)")
        ax[0, 1].plot(tg, mo.THESIS_K_TAU * tg + mo.THESIS_F0, "--", lw=1, label="eq. 2.38")
        ax[0, 1].legend(fontsize=8)
    if (
        data.speed_rad_s is not None
        and fit.thrust_factor is not None
        and fit.speed_residual_n is not None
    ):
        w = data.speed_rad_s
        wg = np.linspace(0.0, float(w.max()), 100)
        label = f"b = {fit.thrust_factor:.3e}"
        residual = fit.speed_residual_n
        _panel(ax[0, 2], ax[1, 2], w, f, wg, fit.thrust_factor * wg**2, label, residual,
               "rotor speed ω (rad/s)")
        ax[0, 2].legend(fontsize=8)
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    fig.suptitle("Motor and propeller identification (eq. 2.37, 2.38, f = b ω²)")
    fig.tight_layout()
    png = out / "motor_fit.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def synth_bench(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    pwm = np.repeat(np.arange(1000.0, 2001.0, 25.0), max(1, args.repeat))
    header, rows = mo.sample_bench(rng, pwm, noise=args.noise)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.6g}" for v in r])
    print(f"wrote {out}: {len(rows)} rows sampled on eq. 2.37-2.38 with {args.noise:.1%} noise")
    return 0

