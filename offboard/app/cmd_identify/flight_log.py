"""``offboard identify flight LOG.jsonl``: mass or thrust scale and inertia from our flight log."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from offboard.app.cmd_identify.common import emit, estimate_json, load_vehicle_file, maybe_write
from offboard.core.ident import flight as fl
from offboard.core.types import VehicleParams
from offboard.io.flightlog import read_flight_log


def _span(args: argparse.Namespace) -> dict[str, Any]:
    """The span of the log both identifications use (--t0/--t1, --z-min, --blocks)."""
    return {"t_start": args.t0, "t_end": args.t1, "z_min_m": args.z_min, "blocks": args.blocks}


def _thrust_text(
    path: Path, meta: dict[str, Any], series: fl.FlightSeries, th: fl.ThrustResult, m_file: float
) -> list[str]:
    if th.accel_bias_z_m_s2 is not None:
        bias = (
            "  accelerometer z bias on the ground at rest: "
            f"{th.accel_bias_z_m_s2:+.4f} m/s^2 ({th.rest_samples} samples), removed"
        )
    elif th.method == "imu specific force":
        bias = "  accelerometer z bias: no rest on the ground in the log, not removed"
    else:
        bias = "  (no accelerometer used)"
    return [
        f"flight log {path} ({meta.get('source', '?')}): {series.tick_t.size} ticks, "
        f"{series.imu_t.size} imu, {series.act_t.size} actuators records",
        f"  thrust: {th.method} against {th.thrust_source}, {th.theta.n} samples, "
        f"residual rms {th.residual_rms_m_s2:.3f} m/s^2",
        bias,
        f"  acceleration per logged newton theta = {th.theta.value:.5f} 1/kg "
        f"(95 % CI {th.theta.ci_low:.5f} .. {th.theta.ci_high:.5f})",
        f"  equivalent mass 1/theta = {th.mass_kg.value:.4f} kg (95 % CI {th.mass_kg.ci_low:.4f}"
        f" .. {th.mass_kg.ci_high:.4f}); vehicle file {m_file:.4f} kg "
        f"({100.0 * (th.mass_kg.value / m_file - 1.0):+.2f} %)",
        f"  or thrust-curve scale theta m_file = {th.thrust_scale.value:.4f} (95 % CI "
        f"{th.thrust_scale.ci_low:.4f} .. {th.thrust_scale.ci_high:.4f})",
        f"  hover thrust {th.hover_thrust_n.value:.3f} N (95 % CI {th.hover_thrust_n.ci_low:.3f}"
        f" .. {th.hover_thrust_n.ci_high:.3f}), thrust_norm {th.hover_thrust_norm:.3f} through "
        f"the file's motor curve",
    ]


def _thrust_report(th: fl.ThrustResult, m_file: float) -> dict[str, Any]:
    return {
        "method": th.method,
        "thrust_source": th.thrust_source,
        "theta_per_kg": estimate_json(th.theta),
        "mass_kg": estimate_json(th.mass_kg),
        "thrust_scale": estimate_json(th.thrust_scale),
        "hover_thrust_n": estimate_json(th.hover_thrust_n),
        "hover_thrust_norm": th.hover_thrust_norm,
        "residual_rms_m_s2": th.residual_rms_m_s2,
        "file_mass_kg": m_file,
        "accel_bias_z_m_s2": th.accel_bias_z_m_s2,
        "rest_samples": th.rest_samples,
    }


def _apply_thrust(
    args: argparse.Namespace, params: VehicleParams, prov: dict[str, str], th: fl.ThrustResult,
    src: str,
) -> VehicleParams:
    """The thrust error taken as a mass error, or as a scale of the thrust curve."""
    if args.attribute == "mass":
        prov["mass_kg"] = f"{src}; 95 % CI {th.mass_kg.ci_low:.4f} .. {th.mass_kg.ci_high:.4f} kg"
        return replace(params, mass_kg=th.mass_kg.value)
    s = th.thrust_scale.value
    c = params.motor
    for k in ("motor.a2", "motor.a1", "thrust_factor"):
        prov[k] = (
            f"{src}; scaled by the thrust scale {s:.4f} (95 % CI "
            f"{th.thrust_scale.ci_low:.4f} .. {th.thrust_scale.ci_high:.4f})"
        )
    # real force = s * logged force: PWM'(f) = PWM(f / s)
    return replace(
        params,
        motor=replace(c, a2=c.a2 / s**2, a1=c.a1 / s),
        thrust_factor=params.thrust_factor * s,
    )


def _inertia_text(ir: fl.InertiaResult, params: VehicleParams) -> list[str]:
    text = [
        f"  rotation: {ir.rates_source} increments over {ir.window_s:.3f} s windows "
        "against the torque impulse of the logged rotor forces"
    ]
    for ax, kap, i_est, fi in zip("xyz", ir.kappa, ir.inertia_kg_m2, params.inertia_kg_m2):
        if not kap.ci_low > 0.0:
            text.append(
                f"    {ax}: NOT IDENTIFIABLE: kappa = {kap.value:.2f} (95 % CI "
                f"{kap.ci_low:.2f} .. {kap.ci_high:.2f}) is not positive: external "
                "torques or too little excitation; pick a calm span (--t0/--t1)"
            )
            continue
        text.append(
            f"    {ax}: kappa = {kap.value:8.2f} rad/s^2 per N m (95 % CI "
            f"{kap.ci_low:.2f} .. {kap.ci_high:.2f}); I_eff = {i_est.value:.5f} kg m^2 "
            f"({i_est.ci_low:.5f} .. {i_est.ci_high:.5f}), file {fi:.5f} "
            f"({100.0 * (i_est.value / fi - 1.0):+.1f} %)"
        )
    return text


def _written_inertia(
    path: Path, ir: fl.InertiaResult, params: VehicleParams, prov: dict[str, str]
) -> VehicleParams:
    """``params`` with the identified inertias, or FlightDataError when they are not sound."""
    if not all(k.ci_low > 0.0 for k in ir.kappa):
        raise fl.FlightDataError(
            "inertia not written: an axis is not identifiable (its kappa interval is not"
            " positive)"
        )
    worst = max(k.rel_half_width for k in ir.kappa)
    if worst > 0.1:
        raise fl.FlightDataError(
            f"inertia not written: a 95 % CI is +-{100 * worst:.0f} % wide (> 10 %); "
            "fly with more attitude excitation"
        )
    cis = ", ".join(f"{e.ci_low:.5f}..{e.ci_high:.5f}" for e in ir.inertia_kg_m2)
    prov["inertia_kg_m2"] = (
        f"offboard identify flight {path.as_posix()}: rate "
        f"increments vs torque impulse; 95 % CI [{cis}]"
    )
    vals = tuple(round(e.value, 6) for e in ir.inertia_kg_m2)
    return replace(params, inertia_kg_m2=vals)  # type: ignore[arg-type]


def _inertia(
    args: argparse.Namespace,
    series: fl.FlightSeries,
    params: VehicleParams,
    prov: dict[str, str],
    text: list[str],
    report: dict[str, Any],
) -> VehicleParams:
    """The inertia part: its lines and report, and with --inertia the params to write."""
    try:
        ir = fl.identify_inertia(series, params, window_s=args.window, **_span(args))
    except fl.FlightDataError as exc:
        text.append(f"  inertia: not identified ({exc})")
        report["inertia"] = {"error": str(exc)}
        if args.inertia and args.write:
            raise
        return params
    text.extend(_inertia_text(ir, params))
    q = (params.arm_m * ir.kappa[0].value, params.arm_m * ir.kappa[1].value, ir.kappa[2].value)
    text.append(
        f"    thesis gains q1 = h/I_x = {q[0]:.2f}, q2 = h/I_y = {q[1]:.2f} "
        f"(1/(kg m)), q3 = 1/I_z = {q[2]:.2f} (1/(kg m^2))"
    )
    report["inertia"] = {
        "rates_source": ir.rates_source,
        "window_s": ir.window_s,
        "kappa_rad_s2_per_nm": [estimate_json(k) for k in ir.kappa],
        "identifiable": [k.ci_low > 0.0 for k in ir.kappa],
        "inertia_kg_m2": [estimate_json(k) for k in ir.inertia_kg_m2],
        "file_inertia_kg_m2": list(params.inertia_kg_m2),
        "q_gains": q,
    }
    return _written_inertia(Path(args.input), ir, params, prov) if args.inertia else params


def flight(args: argparse.Namespace) -> int:
    path = Path(args.input)
    meta, records = read_flight_log(path)
    series = fl.extract_series(records)
    params, prov, _ = load_vehicle_file(args.vehicle)
    th = fl.identify_thrust(
        series,
        params,
        source=args.source,
        use_imu=args.method == "imu",
        rest_bias=not args.keep_bias,
        **_span(args),
    )
    text = _thrust_text(path, meta, series, th, params.mass_kg)
    report: dict[str, Any] = {
        "input": str(path),
        "meta_source": meta.get("source"),
        "skipped_records": series.skipped,
        "thrust": _thrust_report(th, params.mass_kg),
    }
    src = (
        f"offboard identify flight {path.as_posix()}: {th.method} vs {th.thrust_source}, "
        f"{th.theta.n} samples"
    )
    params = _apply_thrust(args, params, prov, th, src)
    params = _inertia(args, series, params, prov, text, report)
    maybe_write(args, params, prov, report)
    emit(args, report, text)
    return 0
