"""Motor and propeller curves from a dynamometer table (thesis 2.6, eq. 2.37-2.38).

Input: the columns of an RCbenchmark 1580 CSV export (already split into cells; reading the
file is the caller's job). Columns are found by name and their unit is read from the header
(``Thrust (kgf)``, ``Torque (N·m)``, ``Motor Electrical Speed (RPM)``...) and converted to SI.

Fits, per motor:

- ``PWM_us(f) = a2 f^2 + a1 f + a0`` (eq. 2.37). PWM is the commanded (exact) variable and the
  force is the noisy measurement, so the quadratic is fitted with its residuals taken in force
  (the inverse curve f(PWM) against the measured f, weighted by the relative error), started
  from the ordinary polynomial fit. This removes the bias of regressing PWM on a noisy force.
- ``f = k_tau tau + f0`` (eq. 2.38), so the drag ratio is ``c = 1 / k_tau`` (m).
- ``f = b w^2`` through the origin (w in rad/s) when a speed column is present.

Bad rows are named by CSV line and column: a cell that is not a number makes the table
malformed (:class:`BenchDataError`); empty or NaN cells, saturated rows (PWM at the ESC's
maximum, load cell or current at its rated limit), out-of-range PWM and rows of the wrong sign
are left out of the fits and listed in :attr:`BenchData.excluded`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

FloatArray = npt.NDArray[np.float64]

G0 = 9.80665  # standard gravity, for kgf/gf

# RCbenchmark Series 1580 rated ranges (load cells and power sensing).
RC1580_THRUST_LIMIT_N = 5.0 * G0
RC1580_TORQUE_LIMIT_NM = 2.0
RC1580_CURRENT_LIMIT_A = 40.0

_THRUST_UNITS = {"n": 1.0, "kgf": G0, "kg": G0, "gf": G0 * 1e-3, "g": G0 * 1e-3,
                 "lbf": 4.4482216152605, "ozf": 0.27801385095378}
_TORQUE_UNITS = {"n·m": 1.0, "n.m": 1.0, "nm": 1.0, "n m": 1.0, "n*m": 1.0, "n-m": 1.0,
                 "n⋅m": 1.0, "n·mm": 1e-3, "nmm": 1e-3, "n mm": 1e-3, "kgf·m": G0,
                 "kgf.m": G0, "kgf m": G0}
_SPEED_UNITS = {"rpm": 2.0 * math.pi / 60.0, "rad/s": 1.0, "hz": 2.0 * math.pi,
                "rps": 2.0 * math.pi, "1/s": 2.0 * math.pi}
_PWM_UNITS = {"µs": 1.0, "μs": 1.0, "us": 1.0, "ms": 1000.0}
_VOLT_UNITS = {"v": 1.0}
_CURRENT_UNITS = {"a": 1.0, "ma": 1e-3}

# (role, name patterns (lower case, first match wins), unit table, required)
_ROLES: tuple[tuple[str, tuple[str, ...], dict[str, float], bool], ...] = (
    ("pwm", ("esc signal", "pwm", "esc", "throttle pwm"), _PWM_UNITS, True),
    ("thrust", ("thrust",), _THRUST_UNITS, True),
    ("torque", ("torque",), _TORQUE_UNITS, False),
    ("speed", ("motor optical speed", "motor speed", "motor electrical speed", "speed", "rpm"),
     _SPEED_UNITS, False),
    ("voltage", ("voltage",), _VOLT_UNITS, False),
    ("current", ("current",), _CURRENT_UNITS, False),
)

_HEADER_RE = re.compile(r"^\s*(.*?)\s*[(\[]\s*([^)\]]*?)\s*[)\]]\s*$")


class BenchDataError(ValueError):
    """A malformed dynamometer table; the message names the line and the column."""


@dataclass(frozen=True, slots=True)
class Excluded:
    line: int
    column: str
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}, column {self.column!r}: {self.reason}"


@dataclass(frozen=True, slots=True)
class BenchLimits:
    pwm_min_us: float = 800.0  # below: not a PWM in us (wrong unit or not armed)
    pwm_max_us: float = 2000.0  # at or above: the ESC saturates
    thrust_limit_n: float = RC1580_THRUST_LIMIT_N
    torque_limit_nm: float = RC1580_TORQUE_LIMIT_NM
    current_limit_a: float = RC1580_CURRENT_LIMIT_A
    saturation_margin: float = 0.98  # a reading above margin * limit counts as saturated
    min_force_fraction: float = 0.02  # rows below this fraction of the largest force: motor idle


@dataclass(frozen=True, slots=True)
class BenchData:
    """SI columns of the rows kept for the fits (one entry per kept row)."""

    line: tuple[int, ...]
    pwm_us: FloatArray
    force_n: FloatArray
    torque_nm: FloatArray | None
    speed_rad_s: FloatArray | None
    voltage_v: FloatArray | None
    current_a: FloatArray | None
    columns: dict[str, str]  # role -> header as written
    excluded: tuple[Excluded, ...]
    notes: tuple[str, ...] = ()


def _unit_key(unit: str) -> str:
    return unit.strip().lower().replace("\u00b7", "·").replace(" ", " ")


def _find_columns(header: Sequence[str]) -> dict[str, tuple[int, float]]:
    """role -> (column index, factor to SI). Raises on a known column with an unknown unit."""
    parsed: list[tuple[str, str | None]] = []
    for h in header:
        m = _HEADER_RE.match(h)
        parsed.append((m.group(1).strip().lower(), m.group(2)) if m else (h.strip().lower(), None))
    found: dict[str, tuple[int, float]] = {}
    used: set[int] = set()
    for role, patterns, units, required in _ROLES:
        idx = -1
        for pat in patterns:
            for i, (name, _u) in enumerate(parsed):
                if i not in used and (name == pat or name.startswith(pat)):
                    idx = i
                    break
            if idx >= 0:
                break
        if idx < 0:
            if required:
                raise BenchDataError(
                    f"header: no {role} column (looked for {', '.join(repr(p) for p in patterns)};"
                    f" columns are {', '.join(repr(h) for h in header)})")
            continue
        unit = parsed[idx][1]
        if unit is None:
            raise BenchDataError(f"header, column {header[idx]!r}: no unit in parentheses "
                                 f"(expected one of {', '.join(units)})")
        key = _unit_key(unit)
        if key not in units:
            raise BenchDataError(f"header, column {header[idx]!r}: unknown {role} unit {unit!r} "
                                 f"(expected one of {', '.join(units)})")
        found[role] = (idx, units[key])
        used.add(idx)
    return found


Columns = dict[str, tuple[int, float]]  # role -> (column index, factor to SI)


def parse_bench_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    first_line: int = 2,
    limits: BenchLimits | None = None,
) -> BenchData:
    """Validate and convert a dynamometer table. ``first_line`` is the CSV line of ``rows[0]``."""
    lim = limits or BenchLimits()
    cols = _find_columns(header)
    values, lines, excluded = _read_rows(header, rows, cols, first_line)
    arr = {r: np.asarray(v, dtype=np.float64) for r, v in values.items()}
    notes: list[str] = []
    # Sign conventions: a pusher mount or a CW propeller reads negative; flip whole columns.
    for role in ("thrust", "torque"):
        if role in arr and np.nanmedian(arr[role]) < 0.0:
            arr[role] = -arr[role]
            notes.append(f"column {header[cols[role][0]]!r} is negative overall: sign flipped")
    keep = _screen(arr, lim, _Flagger(header, cols, arr, lines, excluded))
    excluded.sort(key=lambda e: e.line)
    idx = np.flatnonzero(keep)

    def opt(role: str) -> FloatArray | None:
        if role not in arr:
            return None
        a = arr[role][idx]
        return a if bool(np.all(np.isfinite(a))) else None

    speed = opt("speed")
    if "speed" in arr and speed is None:
        notes.append(f"column {header[cols['speed'][0]]!r} has gaps: b not fitted")
    if speed is not None and float(np.min(speed)) <= 0.0:
        notes.append(f"column {header[cols['speed'][0]]!r} reads zero while thrust is produced:"
                     " b not fitted")
        speed = None
    return BenchData(
        line=tuple(lines[j] for j in idx),
        pwm_us=arr["pwm"][idx],
        force_n=arr["thrust"][idx],
        torque_nm=opt("torque"),
        speed_rad_s=speed,
        voltage_v=opt("voltage"),
        current_a=opt("current"),
        columns={r: header[i] for r, (i, _f) in cols.items()},
        excluded=tuple(excluded),
        notes=tuple(notes),
    )


def _cell_value(cell: str, line: int, column: str) -> float:
    """A cell as a float: empty or NaN spellings give NaN, one decimal comma is accepted."""
    if cell == "" or cell.lower() in ("nan", "-nan", "n/a", "na"):
        return math.nan
    try:
        v = float(cell.replace(",", ".")) if cell.count(",") == 1 and "." not in cell \
            else float(cell)
    except ValueError:
        raise BenchDataError(f"line {line}, column {column!r}: {cell!r} is not a number") from None
    if math.isinf(v):
        raise BenchDataError(f"line {line}, column {column!r}: infinite value")
    return v


def _read_rows(
    header: Sequence[str], rows: Sequence[Sequence[str]], cols: Columns, first_line: int
) -> tuple[dict[str, list[float]], list[int], list[Excluded]]:
    """The rows' values per role (SI), their CSV lines, and the rows left out (a NaN in the
    PWM, thrust or torque column)."""
    n_cols = len(header)
    values: dict[str, list[float]] = {r: [] for r in cols}
    lines: list[int] = []
    excluded: list[Excluded] = []
    for k, row in enumerate(rows):
        line = first_line + k
        if len(row) == 0 or all(not c.strip() for c in row):
            continue
        if len(row) != n_cols:
            raise BenchDataError(f"line {line}: {len(row)} cells, the header has {n_cols}")
        vals: dict[str, float] = {}
        bad: Excluded | None = None
        for role, (i, factor) in cols.items():
            v = _cell_value(row[i].strip(), line, header[i])
            if math.isnan(v) and bad is None and role in ("pwm", "thrust", "torque"):
                bad = Excluded(line, header[i], "empty or NaN")
            vals[role] = v * factor
        if bad is not None:
            excluded.append(bad)
            continue
        for role in values:
            values[role].append(vals[role])
        lines.append(line)
    if not lines:
        raise BenchDataError("no data rows")
    return values, lines, excluded


class _Flagger:
    """Marks rows as excluded, once each, with the first reason that applies."""

    def __init__(
        self,
        header: Sequence[str],
        cols: Columns,
        arr: dict[str, FloatArray],
        lines: list[int],
        excluded: list[Excluded],
    ) -> None:
        self.header, self.cols, self.arr, self.lines = header, cols, arr, lines
        self.excluded = excluded
        self.keep = np.ones(len(lines), dtype=bool)

    def __call__(self, mask: npt.NDArray[np.bool_], role: str, reason: str) -> None:
        i, factor = self.cols[role]
        for j in np.flatnonzero(mask & self.keep):
            v = self.arr[role][j] / factor
            self.excluded.append(Excluded(self.lines[j], self.header[i], reason.format(v=v)))
        self.keep[mask] = False


def _screen(arr: dict[str, FloatArray], lim: BenchLimits, flag: _Flagger) -> npt.NDArray[np.bool_]:
    """Exclude implausible (wrong unit), saturated, wrong-sign and idle rows; the rows kept."""
    pwm = arr["pwm"]
    f = arr["thrust"]
    keep = flag.keep
    flag((pwm < lim.pwm_min_us) | (pwm > 2500.0), "pwm",
         "PWM {v:g} outside the plausible pulse range (wrong unit?)")
    flag(pwm >= lim.pwm_max_us, "pwm", "PWM {v:g} at the ESC's maximum: saturated")
    flag(np.abs(f) > 1.5 * lim.thrust_limit_n, "thrust",
         "thrust {v:g} beyond the load cell's range (wrong unit?)")
    flag(np.abs(f) >= lim.saturation_margin * lim.thrust_limit_n, "thrust",
         "thrust {v:g} at the load cell's limit: saturated")
    if "torque" in arr:
        flag(np.isnan(arr["torque"]), "torque", "empty or NaN")
        flag(np.abs(arr["torque"]) > 1.5 * lim.torque_limit_nm, "torque",
             "torque {v:g} beyond the load cell's range (wrong unit?)")
        flag(np.abs(arr["torque"]) >= lim.saturation_margin * lim.torque_limit_nm, "torque",
             "torque {v:g} at the load cell's limit: saturated")
    if "current" in arr:
        flag(arr["current"] >= lim.saturation_margin * lim.current_limit_a, "current",
             "current {v:g} at the rated limit: saturated")
    fmax = float(np.nanmax(np.where(keep, f, -np.inf))) if keep.any() else 0.0
    flag(f < -0.05 * max(fmax, 1e-9), "thrust", "thrust {v:g} of the wrong sign")
    if "torque" in arr:
        tmax = float(np.nanmax(np.where(keep, arr["torque"], -np.inf))) if keep.any() else 0.0
        flag(arr["torque"] < -0.05 * max(tmax, 1e-9), "torque", "torque {v:g} of the wrong sign")
    flag(f < lim.min_force_fraction * fmax, "thrust",
         "thrust {v:g} below the start-up threshold: motor idle")
    return keep


# --- fits -----------------------------------------------------------------------------------


def force_of_pwm(coeffs: FloatArray | Sequence[float], pwm_us: FloatArray) -> FloatArray:
    """Rising-branch inverse of eq. 2.37: f(PWM) for PWM = a2 f^2 + a1 f + a0."""
    a2, a1, a0 = float(coeffs[0]), float(coeffs[1]), float(coeffs[2])
    c = a0 - pwm_us
    if abs(a2) < 1e-12:
        return np.asarray(-c / a1, dtype=np.float64)
    disc = np.maximum(a1 * a1 - 4.0 * a2 * c, 0.0)
    return np.asarray((-a1 + np.sqrt(disc)) / (2.0 * a2), dtype=np.float64)


def pwm_of_force(coeffs: FloatArray | Sequence[float], f: FloatArray) -> FloatArray:
    """PWM_us = a2 f^2 + a1 f + a0 (eq. 2.37)."""
    return np.asarray((coeffs[0] * f + coeffs[1]) * f + coeffs[2], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class MotorFit:
    a: tuple[float, float, float]  # (a2, a1, a0) of eq. 2.37
    a_se: tuple[float, float, float]  # standard errors
    pwm_residual_us: FloatArray  # PWM - PWM_fit(f)
    force_residual_n: FloatArray  # f - f_fit(PWM)
    k_tau_n_per_nm: float | None  # slope of f = k_tau tau + f0 (eq. 2.38)
    k_tau_se: float | None
    f0_n: float | None
    f0_se: float | None
    tau_residual_n: FloatArray | None  # f - (k_tau tau + f0)
    drag_ratio_m: float | None  # c = 1 / k_tau
    drag_ratio_se_m: float | None
    thrust_factor: float | None  # b of f = b w^2 (N s^2 / rad^2)
    thrust_factor_se: float | None
    speed_residual_n: FloatArray | None
    n_rows: int
    notes: tuple[str, ...] = field(default=())

    def rms(self, a: FloatArray | None) -> float:
        return float(np.sqrt(np.mean(a**2))) if a is not None and a.size else math.nan


def _se(jac: FloatArray, resid: FloatArray) -> FloatArray:
    n, p = jac.shape
    s2 = float(resid @ resid) / max(n - p, 1)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    return np.asarray(np.sqrt(np.diag(cov)), dtype=np.float64)


def fit_motor(data: BenchData, relative_weights: bool = True) -> MotorFit:
    """Fit eq. 2.37, eq. 2.38 and f = b w^2 on the kept rows."""
    pwm, f = data.pwm_us, data.force_n
    n = pwm.size
    if n < 4:
        raise BenchDataError(f"only {n} usable rows after exclusions: need at least 4 for eq. 2.37")
    if float(np.ptp(f)) <= 0.0:
        raise BenchDataError("the thrust column does not vary: no curve to fit")
    notes: list[str] = []
    a_init = np.polyfit(f, pwm, 2)
    floor = 0.02 * float(np.max(f))
    sigma = np.maximum(f, floor) if relative_weights else np.ones_like(f)

    def resid(a: FloatArray) -> FloatArray:
        return np.asarray((force_of_pwm(a, pwm) - f) / sigma, dtype=np.float64)

    sol = least_squares(resid, a_init, x_scale=np.abs(a_init) + 1e-9, method="lm")
    a = np.asarray(sol.x, dtype=np.float64)
    if not sol.success:
        notes.append(f"eq. 2.37 refinement did not converge ({sol.message}); polynomial fit kept")
        a = a_init
    a_se = _se(np.asarray(sol.jac, dtype=np.float64), np.asarray(sol.fun, dtype=np.float64))
    if a[0] < 0.0:
        vertex = -a[1] / (2.0 * a[0])
        if float(np.max(f)) > vertex:
            notes.append(f"eq. 2.37 fit peaks at {vertex:.2f} N, below the largest measured force")
    pwm_res = pwm - pwm_of_force(a, f)
    f_res = f - force_of_pwm(a, pwm)

    k_tau = k_se = f0 = f0_se = c = c_se = None
    tau_res = None
    if data.torque_nm is not None:
        tau = data.torque_nm
        X = np.column_stack([tau, np.ones_like(tau)])
        coef, *_ = np.linalg.lstsq(X, f, rcond=None)
        tau_res = f - X @ coef
        se = _se(X, tau_res)
        k_tau, f0 = float(coef[0]), float(coef[1])
        k_se, f0_se = float(se[0]), float(se[1])
        if k_tau > 0.0:
            c = 1.0 / k_tau
            c_se = k_se / k_tau**2
        else:
            notes.append("force does not rise with torque: drag ratio c not computed")
    b = b_se = None
    w_res = None
    if data.speed_rad_s is not None:
        w2 = data.speed_rad_s**2
        wt = 1.0 / sigma**2 if relative_weights else np.ones_like(f)
        b = float(np.sum(wt * f * w2) / np.sum(wt * w2 * w2))
        w_res = f - b * w2
        b_se = float(_se((w2 / sigma)[:, None], w_res / sigma)[0])
    return MotorFit(
        a=(float(a[0]), float(a[1]), float(a[2])),
        a_se=(float(a_se[0]), float(a_se[1]), float(a_se[2])),
        pwm_residual_us=pwm_res,
        force_residual_n=f_res,
        k_tau_n_per_nm=k_tau, k_tau_se=k_se, f0_n=f0, f0_se=f0_se, tau_residual_n=tau_res,
        drag_ratio_m=c, drag_ratio_se_m=c_se,
        thrust_factor=b, thrust_factor_se=b_se, speed_residual_n=w_res,
        n_rows=n, notes=tuple(notes),
    )


# --- synthetic bench data (tests, demos) ----------------------------------------------------

THESIS_PWM_COEFFS = (-13.0701, 227.6249, 1036.3)  # eq. 2.37
THESIS_K_TAU = 72.17  # eq. 2.38
THESIS_F0 = -0.047


def sample_bench(
    rng: np.random.Generator,
    pwm_us: FloatArray,
    noise: float = 0.02,
    coeffs: Sequence[float] = THESIS_PWM_COEFFS,
    k_tau: float = THESIS_K_TAU,
    f0: float = THESIS_F0,
    thrust_factor: float = 1.4e-5,
    voltage_v: float = 14.8,
) -> tuple[list[str], list[list[float]]]:
    """An RCbenchmark-style table sampled on eq. 2.37 and 2.38 with relative Gaussian noise.

    Thrust in kgf (the export's default), torque in N m, speed in rpm. Returns (header, rows).
    """
    f = force_of_pwm(np.asarray(coeffs, dtype=np.float64), pwm_us)
    f = np.maximum(f, 0.0)
    tau = (f - f0) / k_tau  # eq. 2.38 solved for tau
    w = np.sqrt(f / thrust_factor)
    eff = 0.7
    power_w = tau * w / eff
    n = pwm_us.size

    def noisy(x: FloatArray, rel: float) -> FloatArray:
        return np.asarray(x * (1.0 + rel * rng.standard_normal(n)), dtype=np.float64)

    f_m, tau_m, w_m = noisy(f, noise), noisy(tau, noise), noisy(w, noise / 4.0)
    volt = voltage_v - 0.02 * power_w / voltage_v
    cur = power_w / volt
    header = ["Time (s)", "ESC signal (µs)", "Torque (N·m)", "Thrust (kgf)", "Voltage (V)",
              "Current (A)", "Motor Electrical Speed (RPM)", "Electrical Power (W)"]
    rows = [
        [0.25 * i, float(pwm_us[i]), float(tau_m[i]), float(f_m[i] / G0), float(volt[i]),
         float(cur[i]), float(w_m[i] * 60.0 / (2.0 * math.pi)), float(volt[i] * cur[i])]
        for i in range(n)
    ]
    return header, rows
