"""``offboard identify pendulum|geometry|motor|flight``: vehicle parameters from measurements.

Each subcommand prints what it found (``--json`` for one JSON object) and, with ``--write PATH``,
writes the vehicle file ``--vehicle`` (default ``s500``) updated with the identified numbers and
their provenance (``--write`` alone... is not allowed: name the output, which may be the input).

    offboard identify pendulum mission_configs/bench/s500_pendulum.yaml
    offboard identify geometry mission_configs/bench/s500_geometry.yaml
    offboard identify motor DATA.csv --plot out/motor
    offboard identify flight LOG.jsonl
    offboard identify synth-bench OUT.csv --noise 0.02     # test data on eq. 2.37-2.38
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from offboard.app import args as checks
from offboard.config.errors import ConfigError
from offboard.config.paths import resolve
from offboard.config.vehicle import dump_vehicle, load_vehicle, load_vehicle_provenance
from offboard.core import model
from offboard.core.ident import flight as fl
from offboard.core.ident import geometry as geo
from offboard.core.ident import motor as mo
from offboard.core.ident import pendulum as pe
from offboard.core.types import VehicleParams
from offboard.io.flightlog import FlightLogError, read_flight_log

TABLE_2_1 = (0.0126, 0.0125, 0.0235)  # pendulum, thesis Table 2.1
TABLE_2_2 = (0.0122, 0.0122, 0.0232)  # geometry, thesis Table 2.2 (text below it)
TABLE_3_1 = (0.01275, 0.01278, 0.02271)  # CAD, thesis Table 3.1


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--vehicle",
            default="s500",
            help="vehicle file to start from (name or path; default s500)",
        )
        sp.add_argument(
            "--write",
            metavar="PATH",
            help="write the updated vehicle file to PATH (may be the input)",
        )
        sp.add_argument("--json", action="store_true", help="one JSON object on stdout")

    sp = sub.add_parser("pendulum", help="trifilar pendulum periods -> inertia (eq. 2.34)")
    sp.add_argument("input", help="pendulum YAML (see mission_configs/bench/s500_pendulum.yaml)")
    common(sp)
    sp = sub.add_parser("geometry", help="cylinders and rods -> inertia (eq. 2.35-2.36)")
    sp.add_argument("input", help="geometry YAML (see mission_configs/bench/s500_geometry.yaml)")
    sp.add_argument(
        "--arms", type=checks.count(1, 64), help="override n_arms (the thesis prints 1)"
    )
    common(sp)
    sp = sub.add_parser("motor", help="dynamometer CSV -> PWM(f), f(tau), b, c (eq. 2.37-2.38)")
    sp.add_argument("input", help="RCbenchmark 1580 CSV export")
    sp.add_argument(
        "--plot", type=checks.out_dir(), metavar="DIR", help="write motor_fit.png to DIR"
    )
    sp.add_argument(
        "--pwm-max",
        type=checks.real(gt=0.0, le=100_000.0, unit="us"),
        default=2000.0,
        help="ESC maximum: rows at or above are saturated (us)",
    )
    sp.add_argument("--strict", action="store_true", help="any bad row is an error")
    sp.add_argument(
        "--unweighted", action="store_true", help="absolute (not relative) force errors in the fits"
    )
    common(sp)
    sp = sub.add_parser("flight", help="flight log -> mass or thrust scale, hover, inertia")
    sp.add_argument("input", help="flight log (JSONL, offboard.flightlog/1)")
    sp.add_argument(
        "--source",
        choices=("auto", "actuators", "cmd"),
        default="auto",
        help="where the applied thrust comes from (auto: actuators if logged)",
    )
    sp.add_argument(
        "--method",
        choices=("imu", "velocity"),
        default="imu",
        help="specific force (IMU records) or state-velocity increments",
    )
    sp.add_argument(
        "--keep-bias",
        action="store_true",
        help="do not remove the accelerometer bias measured at rest before take-off",
    )
    sp.add_argument(
        "--attribute",
        choices=("mass", "thrust-scale"),
        default="mass",
        help="with --write: the thrust error is a mass error or a curve scale",
    )
    sp.add_argument(
        "--inertia", action="store_true", help="with --write: also write the identified inertias"
    )
    sp.add_argument(
        "--t0",
        type=checks.real(ge=-1e9, le=1e9, unit="s"),
        default=-math.inf,
        help="start of the span used (s)",
    )
    sp.add_argument(
        "--t1",
        type=checks.real(ge=-1e9, le=1e9, unit="s"),
        default=math.inf,
        help="end of the span used (s)",
    )
    sp.add_argument(
        "--z-min",
        type=checks.real(ge=-100.0, le=100.0, unit="m"),
        default=0.15,
        help="airborne above this height (m)",
    )
    sp.add_argument(
        "--window",
        type=checks.real(gt=0.0, le=60.0, unit="s"),
        default=0.1,
        help="rate-increment window (s)",
    )
    sp.add_argument(
        "--blocks", type=checks.count(2, 10_000), default=10, help="batch-means blocks for the CIs"
    )
    common(sp)
    sp = sub.add_parser("synth-bench", help="write a dynamometer CSV sampled on eq. 2.37-2.38")
    sp.add_argument("output", type=checks.out_file(), help="CSV path")
    sp.add_argument(
        "--noise",
        type=checks.real(ge=0.0, le=1.0),
        default=0.02,
        help="relative noise (0.02 = 2 %%)",
    )
    sp.add_argument("--seed", type=checks.seed(), default=0)
    sp.add_argument(
        "--repeat", type=checks.count(1, 10_000), default=5, help="samples per PWM step"
    )


def run(args: argparse.Namespace) -> int:
    handlers = {
        "pendulum": _pendulum,
        "geometry": _geometry,
        "motor": _motor,
        "flight": _flight,
        "synth-bench": _synth_bench,
    }
    try:
        return handlers[args.what](args)
    except (
        ConfigError,
        mo.BenchDataError,
        fl.FlightDataError,
        FlightLogError,
        ValueError,
        OSError,
    ) as exc:
        print(f"offboard identify {args.what}: {exc}", file=sys.stderr)
        return 2


# --- vehicle files ---------------------------------------------------------------------------


def _load_vehicle(name_or_path: str) -> tuple[VehicleParams, dict[str, str], Path]:
    path = resolve("vehicles", name_or_path)
    return load_vehicle(path), dict(load_vehicle_provenance(path)), path


_HEADER = (
    "{name} vehicle parameters. Every number carries its provenance;\n"
    "`offboard identify ...` rewrites this file from bench or flight data\n"
    "(README section identify)."
)


def _dump_vehicle(params: VehicleParams, prov: dict[str, str], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    dump_vehicle(params, prov, path, header_comment=_HEADER.format(name=params.name))


def _maybe_write(
    args: argparse.Namespace, params: VehicleParams, prov: dict[str, str], report: dict[str, Any]
) -> None:
    if args.write:
        _dump_vehicle(params, prov, Path(args.write))
        report["written"] = args.write


def _emit(args: argparse.Namespace, report: dict[str, Any], text: list[str]) -> None:
    if args.json:
        print(json.dumps(report, indent=1, default=_json_default))
    else:
        print("\n".join(text))
        if report.get("written"):
            print(f"wrote {report['written']}")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _read_yaml(path: Path, schema: str) -> dict[str, Any]:
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "", f"cannot read: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise ConfigError(
            path, "", f"bad YAML: {exc}", line=mark.line + 1 if mark is not None else None
        ) from exc
    if not isinstance(doc, dict) or doc.get("schema") != schema:
        raise ConfigError(path, "schema", f"expected {schema}")
    return doc


def _num(
    path: Path,
    node: dict[str, Any],
    key: str,
    where: str,
    default: float | None = None,
    allow_none: bool = False,
) -> Any:
    full = f"{where}.{key}" if where else key
    if key not in node or node[key] is None:
        if default is not None or allow_none:
            return default
        raise ConfigError(path, full, "required")
    v = node[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise ConfigError(path, full, f"must be a finite number, got {v!r}")
    return float(v)


def _check_keys(path: Path, node: Any, allowed: set[str], where: str) -> dict[str, Any]:
    if not isinstance(node, dict):
        raise ConfigError(path, where, "expected a mapping")
    for k in node:
        if k not in allowed:
            raise ConfigError(
                path,
                f"{where}.{k}" if where else str(k),
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )
    return node


# --- pendulum --------------------------------------------------------------------------------

_LOAD_KEYS = {
    "mass_kg",
    "mass_u_kg",
    "periods_s",
    "times_s",
    "oscillations",
    "resolution_s",
    "inertia_kg_m2",
    "inertia_u_kg_m2",
}


def _load_set(
    path: Path, node: Any, where: str, res_default: float, mres: float
) -> tuple[pe.Load, dict[str, Any]]:
    node = _check_keys(path, node, _LOAD_KEYS, where)
    res = _num(path, node, "resolution_s", where, default=res_default)
    if "periods_s" in node:
        raw = node["periods_s"]
        vals = raw if isinstance(raw, list) else [raw]
        osc = 1
    elif "times_s" in node:
        raw = node["times_s"]
        vals = raw if isinstance(raw, list) else [raw]
        osc = int(_num(path, node, "oscillations", where))
        res = res / osc
    else:
        raise ConfigError(
            path, where, "needs periods_s (one oscillation) or times_s + oscillations"
        )
    try:
        periods = tuple(float(v) / osc for v in vals)
        ps = pe.PeriodSet(periods, res)
    except (TypeError, ValueError) as exc:
        raise ConfigError(path, where, str(exc)) from exc
    mass = _num(path, node, "mass_kg", where)
    mu = _num(path, node, "mass_u_kg", where, default=mres / math.sqrt(12.0))
    return pe.Load(mass, ps, mu), node


def _pendulum(args: argparse.Namespace) -> int:
    path = Path(args.input)
    doc = _read_yaml(path, "offboard.bench.pendulum/1")
    _check_keys(
        path,
        doc,
        {
            "schema",
            "source",
            "period_resolution_s",
            "mass_resolution_kg",
            "disc",
            "radius_m",
            "radius_u_m",
            "wire_length_m",
            "wire_length_u_m",
            "reference",
            "axes",
        },
        "",
    )
    res = _num(path, doc, "period_resolution_s", "", default=0.0)
    mres = _num(path, doc, "mass_resolution_kg", "", default=0.0)
    disc, _ = _load_set(path, doc.get("disc"), "disc", res, mres)
    ref = None
    if doc.get("reference") is not None:
        rl, rnode = _load_set(path, doc["reference"], "reference", res, mres)
        ref = pe.Reference(
            rl,
            _num(path, rnode, "inertia_kg_m2", "reference"),
            _num(path, rnode, "inertia_u_kg_m2", "reference", default=0.0),
        )
    setup = pe.TrifilarSetup(
        disc_mass_kg=disc.mass_kg,
        disc=disc.periods,
        disc_mass_u_kg=disc.mass_u_kg,
        radius_m=_num(path, doc, "radius_m", "", allow_none=True),
        radius_u_m=_num(path, doc, "radius_u_m", "", default=0.0),
        wire_length_m=_num(path, doc, "wire_length_m", "", allow_none=True),
        wire_length_u_m=_num(path, doc, "wire_length_u_m", "", default=0.0),
        reference=ref,
    )
    axes_node = _check_keys(path, doc.get("axes"), {"x", "y", "z"}, "axes")
    bodies = {a: _load_set(path, n, f"axes.{a}", res, mres)[0] for a, n in axes_node.items()}
    result = pe.identify_trifilar(setup, bodies)
    params, prov, vpath = _load_vehicle(args.vehicle)
    text = [
        f"trifilar pendulum ({path}): k = r^2/(4 pi^2 L) = {result.geometry_constant_m:.6g}"
        f" +- {result.geometry_constant_u_m:.2g} m from {result.k_source}"
        f" (r^2/L = {4 * math.pi**2 * result.geometry_constant_m:.4f} m);"
        f" empty disc {result.disc_inertia_kg_m2:.5f} kg m^2"
    ]
    if result.reference_check_kg_m2 is not None and ref is not None:
        text.append(
            f"reference body: {result.reference_check_kg_m2:.5f} kg m^2 computed, "
            f"{ref.inertia_kg_m2:.5f} stated"
        )
    text.append(
        f"{'axis':<5}{'T (s)':>9}{'I (kg m^2)':>13}{'u (1 sigma)':>13}"
        f"{'Table 2.1':>11}{'CAD 3.1':>9}"
    )
    rep_axes: dict[str, Any] = {}
    for i, a in enumerate("xyz"):
        if a not in result.bodies:
            continue
        e = result.bodies[a]
        text.append(
            f"{'I' + a * 2:<5}{e.period_s:>9.4f}{e.value_kg_m2:>13.5f}"
            f"{e.u_kg_m2:>13.5f}{TABLE_2_1[i]:>11.4f}{TABLE_3_1[i]:>9.5f}"
        )
        rep_axes[a] = asdict(e)
    report: dict[str, Any] = {
        "method": "trifilar pendulum, eq. 2.34 with T^2",
        "k_m": result.geometry_constant_m,
        "k_u_m": result.geometry_constant_u_m,
        "k_source": result.k_source,
        "disc_inertia_kg_m2": result.disc_inertia_kg_m2,
        "axes": rep_axes,
        "table_2_1": TABLE_2_1,
    }
    if all(a in result.bodies for a in "xyz"):
        ine = tuple(
            pe.round_to_uncertainty(result.bodies[a].value_kg_m2, result.bodies[a].u_kg_m2)
            for a in "xyz"
        )
        full = ", ".join(f"{result.bodies[a].value_kg_m2:.5f}" for a in "xyz")
        us = ", ".join(f"{result.bodies[a].u_kg_m2:.1e}" for a in "xyz")
        prov["inertia_kg_m2"] = (
            f"offboard identify pendulum {path.as_posix()}: trifilar, eq. 2.34"
            f" with T^2, disc-corrected, k from {result.k_source}"
            f" ({full}; u (1 sigma) = [{us}]; rounded to the 95 % digit)"
        )
        params = replace(params, inertia_kg_m2=ine)  # type: ignore[arg-type]
        _maybe_write(args, params, prov, report)
    elif args.write:
        raise ValueError("--write needs the periods of all three axes x, y, z")
    del vpath
    _emit(args, report, text)
    return 0


# --- geometry --------------------------------------------------------------------------------

_GEO_KEYS = (
    "m_base_kg",
    "r_base_m",
    "h_base_m",
    "m_arm_kg",
    "l_arm_m",
    "m_motor_kg",
    "r_motor_m",
    "h_motor_m",
    "l_m",
)


def _geometry(args: argparse.Namespace) -> int:
    path = Path(args.input)
    doc = _read_yaml(path, "offboard.bench.geometry/1")
    _check_keys(path, doc, {"schema", "source", "n_arms", "n_motors", "arm_model", *_GEO_KEYS}, "")
    arm_model = doc.get("arm_model", "printed")
    if arm_model not in ("printed", "offset-rod"):
        raise ConfigError(path, "arm_model", "expected one of printed, offset-rod")
    kw = {k: _num(path, doc, k, "") for k in _GEO_KEYS}
    n_arms = int(args.arms if args.arms is not None else _num(path, doc, "n_arms", "", 1.0))
    n_mot = int(_num(path, doc, "n_motors", "", 4.0))
    gm = geo.GeometryModel(**kw, n_arms=n_arms, n_motors=n_mot, arm_model=arm_model)
    r = geo.geometry_inertia(gm)
    alt_arms = 4 if n_arms != 4 else 1
    ralt = geo.geometry_inertia(replace(gm, n_arms=alt_arms))
    rod = geo.geometry_inertia(replace(gm, n_arms=4, arm_model="offset-rod"))
    t22 = TABLE_2_2

    def pct(a: float, b: float) -> str:
        return f"{100.0 * (a / b - 1.0):+.1f} %"

    text = [
        f"geometry model ({path}), eq. 2.35-2.36, arms {arm_model}, n_arms = {n_arms}, "
        f"n_motors = {n_mot}, "
        f"model mass {gm.total_mass_kg:.4f} kg",
        f"  Ixx = Iyy = {r.ixx_kg_m2:.5f} kg m^2 ({pct(r.ixx_kg_m2, t22[0])} vs Table 2.2's "
        f"{t22[0]}), Izz = {r.izz_kg_m2:.5f} ({pct(r.izz_kg_m2, t22[2])} vs {t22[2]})",
        "  parts of Izz: " + ", ".join(f"{k} {v:.5f}" for k, v in r.parts_zz.items()),
        f"  with n_arms = {alt_arms}: Ixx = {ralt.ixx_kg_m2:.5f} ({pct(ralt.ixx_kg_m2, t22[0])}),"
        f" Izz = {ralt.izz_kg_m2:.5f} ({pct(ralt.izz_kg_m2, t22[2])}),"
        f" model mass {replace(gm, n_arms=alt_arms).total_mass_kg:.4f} kg",
        f"  4 arms as rods ending at the motors (arm_model offset-rod): Ixx = "
        f"{rod.ixx_kg_m2:.5f} ({pct(rod.ixx_kg_m2, t22[0])}), Izz = {rod.izz_kg_m2:.5f} "
        f"({pct(rod.izz_kg_m2, t22[2])})",
    ]
    report: dict[str, Any] = {
        "method": "geometry, eq. 2.35-2.36",
        "arm_model": arm_model,
        "n_arms": n_arms,
        "n_motors": n_mot,
        "inertia_kg_m2": [r.ixx_kg_m2, r.iyy_kg_m2, r.izz_kg_m2],
        "parts_xx": r.parts_xx,
        "parts_zz": r.parts_zz,
        "model_mass_kg": gm.total_mass_kg,
        "table_2_2": t22,
        "alternative": {
            "n_arms": alt_arms,
            "inertia_kg_m2": [ralt.ixx_kg_m2, ralt.iyy_kg_m2, ralt.izz_kg_m2],
        },
        "offset_rod": {"n_arms": 4, "inertia_kg_m2": [rod.ixx_kg_m2, rod.iyy_kg_m2, rod.izz_kg_m2]},
    }
    params, prov, _ = _load_vehicle(args.vehicle)
    prov["inertia_kg_m2"] = (
        f"offboard identify geometry {path.as_posix()}: eq. 2.35-2.36, "
        f"arms {arm_model}, n_arms = {n_arms}, n_motors = {n_mot}"
    )
    params = replace(params, inertia_kg_m2=(r.ixx_kg_m2, r.iyy_kg_m2, r.izz_kg_m2))
    _maybe_write(args, params, prov, report)
    _emit(args, report, text)
    return 0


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


def _motor(args: argparse.Namespace) -> int:
    path = Path(args.input)
    data = read_bench_csv(path, mo.BenchLimits(pwm_max_us=args.pwm_max))
    if args.strict and data.excluded:
        raise mo.BenchDataError(f"{path}: {data.excluded[0]} ({len(data.excluded)} bad rows)")
    fit = mo.fit_motor(data, relative_weights=not args.unweighted)
    params, prov, _ = _load_vehicle(args.vehicle)
    old = params.motor
    a2, a1, a0 = fit.a
    text = [
        f"dynamometer table {path}: {fit.n_rows} rows used, {len(data.excluded)} left out",
        "  PWM_us = a2 f^2 + a1 f + a0 (eq. 2.37, f per motor in N):",
    ]
    for name, v, se, ref in (
        ("a2", a2, fit.a_se[0], old.a2),
        ("a1", a1, fit.a_se[1], old.a1),
        ("a0", a0, fit.a_se[2], old.a0),
    ):
        text.append(
            f"    {name} = {v:10.4f} +- {se:.3g}   (vehicle file {ref:g}: "
            f"{100.0 * (v / ref - 1.0):+.2f} %)"
        )
    text.append(
        f"    residuals: PWM rms {fit.rms(fit.pwm_residual_us):.2f} us, "
        f"force rms {fit.rms(fit.force_residual_n):.4f} N"
    )
    report: dict[str, Any] = {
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
    src = f"offboard identify motor {path.as_posix()} ({fit.n_rows} rows)"
    new_motor = replace(old, a2=a2, a1=a1, a0=a0)
    for k in ("a2", "a1", "a0"):
        prov[f"motor.{k}"] = f"{src}: eq. 2.37 fit, force-error least squares"
    params = replace(params, motor=new_motor)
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
    if fit.thrust_factor is not None:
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
        params = replace(params, thrust_factor=fit.thrust_factor)
    else:
        text.append("  thrust factor b: no usable speed column, vehicle file value kept")
    f_max = model.force_from_pwm(new_motor, new_motor.pwm_max_us)
    text.append(
        f"  max force per rotor at {new_motor.pwm_max_us:g} us: {f_max:.2f} N; hover "
        f"thrust_norm {model.thrust_norm_from_force(params, params.hover_thrust_n):.3f}"
    )
    report["max_rotor_force_n"] = f_max
    for e in data.excluded[:12]:
        text.append(f"  left out: {e}")
    if len(data.excluded) > 12:
        text.append(f"  ... and {len(data.excluded) - 12} more rows left out")
    for nt in (*data.notes, *fit.notes):
        text.append(f"  note: {nt}")
    if args.plot:
        png = _plot_motor(Path(args.plot), data, fit)
        report["plot"] = str(png)
        text.append(f"  plot: {png}")
    _maybe_write(args, params, prov, report)
    _emit(args, report, text)
    return 0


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
        ax[0, 1].plot(tau, f, ".", ms=3)
        ax[0, 1].plot(
            tg,
            fit.k_tau_n_per_nm * tg + fit.f0_n,
            "-",
            label=f"fit: f = {fit.k_tau_n_per_nm:.2f} τ {fit.f0_n:+.3f}",
        )
        ax[0, 1].plot(tg, mo.THESIS_K_TAU * tg + mo.THESIS_F0, "--", lw=1, label="eq. 2.38")
        ax[0, 1].set_ylabel("f (N)")
        ax[0, 1].legend(fontsize=8)
        ax[1, 1].plot(tau, fit.tau_residual_n, ".", ms=3)
        ax[1, 1].set_xlabel("torque τ (N m)")
        ax[1, 1].set_ylabel("f residual (N)")
    if (
        data.speed_rad_s is not None
        and fit.thrust_factor is not None
        and fit.speed_residual_n is not None
    ):
        w = data.speed_rad_s
        wg = np.linspace(0.0, float(w.max()), 100)
        ax[0, 2].plot(w, f, ".", ms=3)
        ax[0, 2].plot(wg, fit.thrust_factor * wg**2, "-", label=f"b = {fit.thrust_factor:.3e}")
        ax[0, 2].set_ylabel("f (N)")
        ax[0, 2].legend(fontsize=8)
        ax[1, 2].plot(w, fit.speed_residual_n, ".", ms=3)
        ax[1, 2].set_xlabel("rotor speed ω (rad/s)")
        ax[1, 2].set_ylabel("f residual (N)")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    fig.suptitle("Motor and propeller identification (eq. 2.37, 2.38, f = b ω²)")
    fig.tight_layout()
    png = out / "motor_fit.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def _synth_bench(args: argparse.Namespace) -> int:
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


# --- flight ----------------------------------------------------------------------------------


def _est(e: fl.Estimate) -> dict[str, float]:
    return {
        "value": e.value,
        "ci95_low": e.ci_low,
        "ci95_high": e.ci_high,
        "n": e.n,
        "blocks": e.blocks,
    }


def _flight(args: argparse.Namespace) -> int:
    path = Path(args.input)
    meta, records = read_flight_log(path)
    series = fl.extract_series(records)
    params, prov, _ = _load_vehicle(args.vehicle)
    th = fl.identify_thrust(
        series,
        params,
        source=args.source,
        t_start=args.t0,
        t_end=args.t1,
        z_min_m=args.z_min,
        blocks=args.blocks,
        use_imu=args.method == "imu",
        rest_bias=not args.keep_bias,
    )
    m_file = params.mass_kg
    text = [
        f"flight log {path} ({meta.get('source', '?')}): {series.tick_t.size} ticks, "
        f"{series.imu_t.size} imu, {series.act_t.size} actuators records",
        f"  thrust: {th.method} against {th.thrust_source}, {th.theta.n} samples, "
        f"residual rms {th.residual_rms_m_s2:.3f} m/s^2",
        (
            "  accelerometer z bias on the ground at rest: "
            f"{th.accel_bias_z_m_s2:+.4f} m/s^2 ({th.rest_samples} samples), removed"
            if th.accel_bias_z_m_s2 is not None
            else "  accelerometer z bias: no rest on the ground in the log, not removed"
            if th.method == "imu specific force"
            else "  (no accelerometer used)"
        ),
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
    report: dict[str, Any] = {
        "input": str(path),
        "meta_source": meta.get("source"),
        "skipped_records": series.skipped,
        "thrust": {
            "method": th.method,
            "thrust_source": th.thrust_source,
            "theta_per_kg": _est(th.theta),
            "mass_kg": _est(th.mass_kg),
            "thrust_scale": _est(th.thrust_scale),
            "hover_thrust_n": _est(th.hover_thrust_n),
            "hover_thrust_norm": th.hover_thrust_norm,
            "residual_rms_m_s2": th.residual_rms_m_s2,
            "file_mass_kg": m_file,
            "accel_bias_z_m_s2": th.accel_bias_z_m_s2,
            "rest_samples": th.rest_samples,
        },
    }
    src = (
        f"offboard identify flight {path.as_posix()}: {th.method} vs {th.thrust_source}, "
        f"{th.theta.n} samples"
    )
    if args.attribute == "mass":
        prov["mass_kg"] = f"{src}; 95 % CI {th.mass_kg.ci_low:.4f} .. {th.mass_kg.ci_high:.4f} kg"
        params = replace(params, mass_kg=th.mass_kg.value)
    else:
        s = th.thrust_scale.value
        c = params.motor
        # real force = s * logged force: PWM'(f) = PWM(f / s)
        params = replace(
            params,
            motor=replace(c, a2=c.a2 / s**2, a1=c.a1 / s),
            thrust_factor=params.thrust_factor * s,
        )
        for k in ("motor.a2", "motor.a1", "thrust_factor"):
            prov[k] = (
                f"{src}; scaled by the thrust scale {s:.4f} (95 % CI "
                f"{th.thrust_scale.ci_low:.4f} .. {th.thrust_scale.ci_high:.4f})"
            )
    try:
        ir = fl.identify_inertia(
            series,
            params,
            window_s=args.window,
            t_start=args.t0,
            t_end=args.t1,
            z_min_m=args.z_min,
            blocks=args.blocks,
        )
    except fl.FlightDataError as exc:
        text.append(f"  inertia: not identified ({exc})")
        report["inertia"] = {"error": str(exc)}
        if args.inertia and args.write:
            raise
    else:
        text.append(
            f"  rotation: {ir.rates_source} increments over {ir.window_s:.3f} s windows "
            "against the torque impulse of the logged rotor forces"
        )
        file_i = params.inertia_kg_m2
        for ax, kap, i_est, fi in zip("xyz", ir.kappa, ir.inertia_kg_m2, file_i):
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
        q = (params.arm_m * ir.kappa[0].value, params.arm_m * ir.kappa[1].value, ir.kappa[2].value)
        text.append(
            f"    thesis gains q1 = h/I_x = {q[0]:.2f}, q2 = h/I_y = {q[1]:.2f} "
            f"(1/(kg m)), q3 = 1/I_z = {q[2]:.2f} (1/(kg m^2))"
        )
        report["inertia"] = {
            "rates_source": ir.rates_source,
            "window_s": ir.window_s,
            "kappa_rad_s2_per_nm": [_est(k) for k in ir.kappa],
            "identifiable": [k.ci_low > 0.0 for k in ir.kappa],
            "inertia_kg_m2": [_est(k) for k in ir.inertia_kg_m2],
            "file_inertia_kg_m2": list(file_i),
            "q_gains": q,
        }
        if args.inertia:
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
            vals = tuple(round(e.value, 6) for e in ir.inertia_kg_m2)
            params = replace(params, inertia_kg_m2=vals)  # type: ignore[arg-type]
            cis = ", ".join(f"{e.ci_low:.5f}..{e.ci_high:.5f}" for e in ir.inertia_kg_m2)
            prov["inertia_kg_m2"] = (
                f"offboard identify flight {path.as_posix()}: rate "
                f"increments vs torque impulse; 95 % CI [{cis}]"
            )
    _maybe_write(args, params, prov, report)
    _emit(args, report, text)
    return 0
