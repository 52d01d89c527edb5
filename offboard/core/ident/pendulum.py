"""Trifilar pendulum: moments of inertia from oscillation periods (thesis 2.6.1, Table 2.1).

A disc of mass M_d and radius r (attachment radius of the wires) hangs from three wires of
length L. With a body of mass m on it, small torsional oscillations have the period T with

    I_total = (M_d + m) r^2 T^2 / (4 pi^2 L)          (eq. 2.34, T squared: docs/design/model.md)

and the body's inertia is what remains after the empty disc's own (the reference-disc
correction; the thesis writes the disc's contribution off as negligible, its Table 2.1 numbers
are nevertheless consistent only with the correction applied):

    I_body = k [(M_d + m) T^2 - M_d T_d^2],   k = r^2 / (4 pi^2 L).

The geometry constant k comes either from the measured r and L, or from a reference body of
known inertia put on the same disc (k = I_ref / [(M_d + m_ref) T_ref^2 - M_d T_d^2]). The
thesis does not publish r and L but lists a 0.2408 kg reference with I = 0.0052 kg m^2, so the
second route reproduces Table 2.1.

Uncertainties are first order (numerical Jacobian over every measured input, so inputs that
enter twice, such as T_d, are correlated correctly). A period's standard uncertainty combines
the scatter of its repetitions (s^2 / n) with the timing resolution (res^2 / 12).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PeriodSet:
    """Repeated measurements of one oscillation period (s).

    ``periods_s`` are periods of ONE oscillation (a time over N oscillations divided by N);
    ``resolution_s`` is the resolution of each value (the last printed digit, or the
    stopwatch resolution divided by N).
    """

    periods_s: tuple[float, ...]
    resolution_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.periods_s:
            raise ValueError("a period set needs at least one period")
        for i, p in enumerate(self.periods_s):
            if not (math.isfinite(p) and p > 0.0):
                raise ValueError(f"period {i}: must be a positive number of seconds, got {p}")
        if not (math.isfinite(self.resolution_s) and self.resolution_s >= 0.0):
            raise ValueError(f"resolution_s must be >= 0, got {self.resolution_s}")

    @property
    def mean_s(self) -> float:
        return float(np.mean(self.periods_s))

    @property
    def u_s(self) -> float:
        """Standard uncertainty of the mean period."""
        n = len(self.periods_s)
        scatter = float(np.var(self.periods_s, ddof=1)) / n if n >= 2 else 0.0
        return math.sqrt(scatter + self.resolution_s**2 / 12.0)


@dataclass(frozen=True, slots=True)
class Load:
    """One configuration on the disc: a body of ``mass_kg`` (0 for the empty disc)."""

    mass_kg: float
    periods: PeriodSet
    mass_u_kg: float = 0.0


@dataclass(frozen=True, slots=True)
class Reference:
    """A reference body of known inertia, to calibrate k when r and L are not measured."""

    load: Load
    inertia_kg_m2: float
    inertia_u_kg_m2: float = 0.0


@dataclass(frozen=True, slots=True)
class TrifilarSetup:
    disc_mass_kg: float
    disc: PeriodSet
    disc_mass_u_kg: float = 0.0
    radius_m: float | None = None
    radius_u_m: float = 0.0
    wire_length_m: float | None = None
    wire_length_u_m: float = 0.0
    reference: Reference | None = None


@dataclass(frozen=True, slots=True)
class InertiaEstimate:
    value_kg_m2: float
    u_kg_m2: float  # standard uncertainty (k = 1); double it for about 95 %
    period_s: float
    period_u_s: float


@dataclass(frozen=True, slots=True)
class TrifilarResult:
    geometry_constant_m: float  # k = r^2 / (4 pi^2 L)
    geometry_constant_u_m: float
    k_source: str  # "measured r and L" | "reference body"
    disc_inertia_kg_m2: float
    bodies: dict[str, InertiaEstimate]
    reference_check_kg_m2: float | None  # the reference's inertia computed with k (r, L route)


def trifilar_inertia(total_mass_kg: float, radius_m: float, wire_length_m: float,
                     period_s: float) -> float:
    """I = M r^2 T^2 / (4 pi^2 L) (eq. 2.34 with T squared, docs/design/model.md)."""
    return total_mass_kg * radius_m**2 * period_s**2 / (4.0 * math.pi**2 * wire_length_m)


def _propagate(
    fn: Callable[[FloatArray], FloatArray], x: FloatArray, u: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Value and first-order standard uncertainty of fn(x) for independent inputs x +- u."""
    y0 = fn(x)
    var = np.zeros_like(y0)
    for i in range(x.size):
        if u[i] == 0.0:
            continue
        h = u[i] * 1e-3
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        d = (fn(xp) - fn(xm)) / (2.0 * h)
        var += (d * u[i]) ** 2
    return y0, np.sqrt(var)


def identify_trifilar(setup: TrifilarSetup, bodies: Mapping[str, Load]) -> TrifilarResult:
    """Inertia of each body (about the axis it was hung on) with its standard uncertainty."""
    have_geometry = setup.radius_m is not None and setup.wire_length_m is not None
    if not have_geometry and setup.reference is None:
        raise ValueError("the pendulum needs either radius_m and wire_length_m or a reference body")
    if setup.disc_mass_kg <= 0.0:
        raise ValueError(f"disc mass must be > 0, got {setup.disc_mass_kg}")
    names = list(bodies)
    # Flat input vector: [M_d, T_d, (r, L) | (m_ref, T_ref, I_ref), (m_i, T_i)...]
    xs: list[float] = [setup.disc_mass_kg, setup.disc.mean_s]
    us: list[float] = [setup.disc_mass_u_kg, setup.disc.u_s]
    if have_geometry:
        assert setup.radius_m is not None and setup.wire_length_m is not None
        xs += [setup.radius_m, setup.wire_length_m]
        us += [setup.radius_u_m, setup.wire_length_u_m]
    else:
        ref = setup.reference
        assert ref is not None
        xs += [ref.load.mass_kg, ref.load.periods.mean_s, ref.inertia_kg_m2]
        us += [ref.load.mass_u_kg, ref.load.periods.u_s, ref.inertia_u_kg_m2]
    base = len(xs)
    for n in names:
        xs += [bodies[n].mass_kg, bodies[n].periods.mean_s]
        us += [bodies[n].mass_u_kg, bodies[n].periods.u_s]

    def k_of(x: FloatArray) -> float:
        md, td = x[0], x[1]
        if have_geometry:
            return float(x[2] ** 2 / (4.0 * math.pi**2 * x[3]))
        a_ref = (md + x[2]) * x[3] ** 2 - md * td**2
        if a_ref <= 0.0:
            raise ValueError("reference body: its period is too short for its mass (k <= 0)")
        return float(x[4] / a_ref)

    def outputs(x: FloatArray) -> FloatArray:
        md, td = x[0], x[1]
        k = k_of(x)
        out = [k, k * md * td**2]
        for j in range(len(names)):
            m, t = x[base + 2 * j], x[base + 2 * j + 1]
            out.append(k * ((md + m) * t**2 - md * td**2))  # eq. 2.34 (T^2) minus the disc
        return np.asarray(out, dtype=np.float64)

    x = np.asarray(xs, dtype=np.float64)
    y, uy = _propagate(outputs, x, np.asarray(us, dtype=np.float64))
    ests = {
        n: InertiaEstimate(float(y[2 + j]), float(uy[2 + j]), bodies[n].periods.mean_s,
                           bodies[n].periods.u_s)
        for j, n in enumerate(names)
    }
    for n, e in ests.items():
        if e.value_kg_m2 <= 0.0:
            raise ValueError(f"body {n!r}: non-positive inertia {e.value_kg_m2:.3g} kg m^2 "
                             "(period shorter than the empty disc's, or masses swapped?)")
    check = None
    if have_geometry and setup.reference is not None:
        ref = setup.reference
        k = float(y[0])
        check = k * ((setup.disc_mass_kg + ref.load.mass_kg) * ref.load.periods.mean_s**2
                     - setup.disc_mass_kg * setup.disc.mean_s**2)
    return TrifilarResult(
        geometry_constant_m=float(y[0]),
        geometry_constant_u_m=float(uy[0]),
        k_source="measured r and L" if have_geometry else "reference body",
        disc_inertia_kg_m2=float(y[1]),
        bodies=ests,
        reference_check_kg_m2=check,
    )


def round_to_uncertainty(value: float, u: float, coverage: float = 2.0) -> float:
    """Round ``value`` to the decimal place of the leading digit of ``coverage * u`` (the 95 %
    half-width for coverage 2): digits below it are noise. Unchanged when u == 0."""
    half = coverage * u
    if not (half > 0.0 and math.isfinite(half)):
        return value
    place = math.floor(math.log10(half))
    return round(value, -place)


def periods_from_times(times_s: Sequence[float], oscillations: int) -> tuple[float, ...]:
    """Periods of one oscillation from stopwatch times over ``oscillations`` oscillations."""
    if oscillations < 1:
        raise ValueError(f"oscillations must be >= 1, got {oscillations}")
    return tuple(float(t) / oscillations for t in times_s)


def sample_periods(
    inertia_kg_m2: float, body_mass_kg: float, setup: TrifilarSetup, k: float,
    n: int, sigma_s: float, rng: np.random.Generator,
) -> tuple[float, ...]:
    """Synthetic repetitions: the period a body of known inertia gives on ``setup`` (for tests)."""
    md, td = setup.disc_mass_kg, setup.disc.mean_s
    t = math.sqrt((inertia_kg_m2 / k + md * td**2) / (md + body_mass_kg))
    return tuple(float(v) for v in t + sigma_s * rng.standard_normal(n))
