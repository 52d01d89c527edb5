"""``offboard identify pendulum|geometry``: inertia from bench measurements."""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from offboard.app.cmd_identify.common import (
    emit,
    load_vehicle_file,
    maybe_write,
    num,
    opt_num,
    read_bench_file,
    section,
)
from offboard.config.schema import SpecError, config_errors
from offboard.core.ident import geometry as geo
from offboard.core.ident import pendulum as pe

TABLE_2_1 = (0.0126, 0.0125, 0.0235)  # pendulum, thesis Table 2.1
TABLE_2_2 = (0.0122, 0.0122, 0.0232)  # geometry, thesis Table 2.2 (text below it)
TABLE_3_1 = (0.01275, 0.01278, 0.02271)  # CAD, thesis Table 3.1

# --- pendulum --------------------------------------------------------------------------------

_LOAD_KEYS = (
    "inertia_kg_m2",
    "inertia_u_kg_m2",
    "mass_kg",
    "mass_u_kg",
    "oscillations",
    "periods_s",
    "resolution_s",
    "times_s",
)
_PENDULUM_KEYS = (
    "axes",
    "disc",
    "mass_resolution_kg",
    "period_resolution_s",
    "radius_m",
    "radius_u_m",
    "reference",
    "schema",
    "source",
    "wire_length_m",
    "wire_length_u_m",
)


def _load_set(
    node: object, where: str, res_default: float, mres: float
) -> tuple[pe.Load, Mapping[str, object]]:
    m = section(node, _LOAD_KEYS, where)
    res = num(m, "resolution_s", where, default=res_default)
    if "periods_s" in m:
        raw = m["periods_s"]
        osc = 1
    elif "times_s" in m:
        raw = m["times_s"]
        osc = int(num(m, "oscillations", where))
        res = res / osc
    else:
        raise SpecError(where, "needs periods_s (one oscillation) or times_s + oscillations")
    vals = raw if isinstance(raw, list) else [raw]
    try:
        ps = pe.PeriodSet(tuple(float(v) / osc for v in vals), res)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise SpecError(where, str(exc)) from exc
    mass = num(m, "mass_kg", where)
    mu = num(m, "mass_u_kg", where, default=mres / math.sqrt(12.0))
    return pe.Load(mass, ps, mu), m


def _read_pendulum(path: Path) -> tuple[pe.TrifilarSetup, dict[str, pe.Load]]:
    """The trifilar setup and the loaded bodies of a pendulum file (SpecError naming the key)."""
    doc = section(read_bench_file(path, "offboard.bench.pendulum/1"), _PENDULUM_KEYS, "")
    res = num(doc, "period_resolution_s", "", default=0.0)
    mres = num(doc, "mass_resolution_kg", "", default=0.0)
    disc, _ = _load_set(doc.get("disc"), "disc", res, mres)
    ref = None
    if doc.get("reference") is not None:
        rl, rnode = _load_set(doc["reference"], "reference", res, mres)
        ref = pe.Reference(
            rl,
            num(rnode, "inertia_kg_m2", "reference"),
            num(rnode, "inertia_u_kg_m2", "reference", default=0.0),
        )
    setup = pe.TrifilarSetup(
        disc_mass_kg=disc.mass_kg,
        disc=disc.periods,
        disc_mass_u_kg=disc.mass_u_kg,
        radius_m=opt_num(doc, "radius_m", ""),
        radius_u_m=num(doc, "radius_u_m", "", default=0.0),
        wire_length_m=opt_num(doc, "wire_length_m", ""),
        wire_length_u_m=num(doc, "wire_length_u_m", "", default=0.0),
        reference=ref,
    )
    axes_node = section(doc.get("axes"), ("x", "y", "z"), "axes")
    bodies = {a: _load_set(n, f"axes.{a}", res, mres)[0] for a, n in axes_node.items()}
    return setup, bodies


def _pendulum_text(path: Path, result: pe.TrifilarResult, ref: pe.Reference | None) -> list[str]:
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
    return text


def pendulum(args: argparse.Namespace) -> int:
    path = Path(args.input)
    with config_errors(path):
        setup, bodies = _read_pendulum(path)
    result = pe.identify_trifilar(setup, bodies)
    params, prov, _ = load_vehicle_file(args.vehicle)
    text = _pendulum_text(path, result, setup.reference)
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
        maybe_write(args, params, prov, report)
    elif args.write:
        raise ValueError("--write needs the periods of all three axes x, y, z")
    emit(args, report, text)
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


def geometry(args: argparse.Namespace) -> int:
    path = Path(args.input)
    with config_errors(path):
        doc = section(
            read_bench_file(path, "offboard.bench.geometry/1"),
            ("schema", "source", "n_arms", "n_motors", "arm_model", *_GEO_KEYS),
            "",
        )
        arm_model = doc.get("arm_model", "printed")
        if arm_model not in ("printed", "offset-rod"):
            raise SpecError("arm_model", "expected one of printed, offset-rod")
        kw = {k: num(doc, k, "") for k in _GEO_KEYS}
        n_arms = int(args.arms if args.arms is not None else num(doc, "n_arms", "", 1.0))
        n_mot = int(num(doc, "n_motors", "", 4.0))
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
    params, prov, _ = load_vehicle_file(args.vehicle)
    prov["inertia_kg_m2"] = (
        f"offboard identify geometry {path.as_posix()}: eq. 2.35-2.36, "
        f"arms {arm_model}, n_arms = {n_arms}, n_motors = {n_mot}"
    )
    params = replace(params, inertia_kg_m2=(r.ixx_kg_m2, r.iyy_kg_m2, r.izz_kg_m2))
    maybe_write(args, params, prov, report)
    emit(args, report, text)
    return 0

