"""External disturbances of the simulated airframe, as ACCELERATIONS (docs/design/model.md): d_p in
m/s^2
in the lab frame L and d_euler in rad/s^2, entering p'' = ... + d_p and Theta'' = ... + d_Theta.

Models: :class:`Zero`; the chapter-3 gust :class:`Gust` (section 3.8); the chapter-5
:class:`Chaotic` (eq. 5.109-5.110), :class:`Linear` (5.113) and :class:`Constant` (5.114);
a seeded random :class:`Turbulence` (an extra); :class:`Sum` and :class:`Scaled` to compose.
Heavy work (the Lorenz integration, the random draw) happens once at construction; ``at`` is
plain-float evaluation for the simulator's hot path, ``sample`` its vectorised twin
(rows ``dx, dy, dz, dphi, dtheta, dpsi``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from offboard.core.sampling import as_times
from offboard.core.spec import (
    SpecError,
    as_mapping,
    check_keys,
    get_float,
    get_floats,
    get_int,
    get_list,
    get_str,
    join,
)
from offboard.core.types import ZERO3, Vec3

FloatArray = npt.NDArray[np.float64]
Vec6 = tuple[float, float, float, float, float, float]

__all__ = [
    "DISTURBANCE_TYPES",
    "Chaotic",
    "Constant",
    "Disturbance",
    "Gust",
    "Linear",
    "Scaled",
    "Sum",
    "Turbulence",
    "Zero",
    "make_disturbance",
]


@runtime_checkable
class Disturbance(Protocol):
    def at(self, t: float) -> tuple[Vec3, Vec3]:
        """(d_p in m/s^2 (L), d_euler in rad/s^2) at time t (s)."""
        ...

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        """(N, 6) array: dx, dy, dz, dphi, dtheta, dpsi at the times t (N,)."""
        ...


def _vec6(values: tuple[float, ...] | list[float], name: str) -> Vec6:
    out = tuple(float(v) for v in values)
    if len(out) != 6 or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: expected 6 finite numbers, got {values!r}")
    return (out[0], out[1], out[2], out[3], out[4], out[5])


def _split(d: Vec6) -> tuple[Vec3, Vec3]:
    return (d[0], d[1], d[2]), (d[3], d[4], d[5])


# --- deterministic models -----------------------------------------------------------------------


@dataclass(frozen=True)
class Zero:
    """No disturbance."""

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        return ZERO3, ZERO3

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        return np.zeros((as_times(t).shape[0], 6))


@dataclass(frozen=True)
class Gust:
    """The chapter-3 "gust of wind" (thesis section 3.8):
    d1 = [1.5 + 2.5 sin 4t, 1.5 + 2.5 sin 4t, 1.5] N, divided by the mass (docs/design/model.md);
    d2 = [2.5 sin 4t, sin 0.1t, sin 0.1t], printed in N m, taken as rad/s^2 (docs/design/model.md:
    as
    torques they would need rotor forces of -21 to +27 N)."""

    mass_kg: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0.0):
            raise ValueError(f"Gust.mass_kg: must be > 0, got {self.mass_kg}")

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        s4 = math.sin(4.0 * t)
        s01 = math.sin(0.1 * t)
        fxy = (1.5 + 2.5 * s4) / self.mass_kg
        return (fxy, fxy, 1.5 / self.mass_kg), (2.5 * s4, s01, s01)

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        tt = as_times(t)
        s4 = np.sin(4.0 * tt)
        s01 = np.sin(0.1 * tt)
        fxy = (1.5 + 2.5 * s4) / self.mass_kg
        fz = np.full_like(tt, 1.5 / self.mass_kg)
        return np.stack([fxy, fxy, fz, 2.5 * s4, s01, s01], axis=1)


@dataclass(frozen=True)
class Linear:
    """Eq. 5.113: d_i = k_i t, k = [1, -3, 2, 1.5, 2.5, -2.5] 1e-3 (x, y, z, phi, theta, psi)."""

    k: Vec6 = (1e-3, -3e-3, 2e-3, 1.5e-3, 2.5e-3, -2.5e-3)

    def __post_init__(self) -> None:
        object.__setattr__(self, "k", _vec6(self.k, "Linear.k"))

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        k = self.k
        return (k[0] * t, k[1] * t, k[2] * t), (k[3] * t, k[4] * t, k[5] * t)

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        tt = as_times(t)
        out: FloatArray = tt[:, None] * np.asarray(self.k)[None, :]
        return out


@dataclass(frozen=True)
class Constant:
    """Eq. 5.114: d_i = c_i, c = [0.1, 0.3, -0.2, -0.05, -0.25, 0.15]."""

    c: Vec6 = (0.1, 0.3, -0.2, -0.05, -0.25, 0.15)

    def __post_init__(self) -> None:
        object.__setattr__(self, "c", _vec6(self.c, "Constant.c"))

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        return _split(self.c)

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        return np.tile(np.asarray(self.c), (as_times(t).shape[0], 1))


# --- tabulated models (integrated or drawn once) --------------------------------------------------


class _Table:
    """Values y_k (and optionally slopes) of m channels on the grid t_k = k h, k = 0..n-1.
    Evaluation clamps t to [0, t_end]: cubic Hermite with slopes, else linear."""

    hdy: FloatArray | None

    def __init__(self, h: float, y: FloatArray, dy: FloatArray | None) -> None:
        self.h = h
        self.n = y.shape[0]
        self.t_end = (self.n - 1) * h
        self.y = y
        self.hdy = None if dy is None else h * dy
        self._y_rows: list[tuple[float, ...]] = [tuple(r) for r in y.tolist()]
        self._hdy_rows: list[tuple[float, ...]] | None = (
            None if self.hdy is None else [tuple(r) for r in self.hdy.tolist()]
        )

    def at(self, t: float) -> list[float]:
        if t <= 0.0:
            return list(self._y_rows[0])
        if t >= self.t_end:
            return list(self._y_rows[-1])
        x = t / self.h
        k = int(x)
        if k >= self.n - 1:
            k = self.n - 2
        u = x - k
        y0, y1 = self._y_rows[k], self._y_rows[k + 1]
        if self._hdy_rows is None:
            return [a + u * (b - a) for a, b in zip(y0, y1)]
        d0, d1 = self._hdy_rows[k], self._hdy_rows[k + 1]
        um = 1.0 - u
        h00 = (1.0 + 2.0 * u) * um * um
        h10 = u * um * um
        h01 = u * u * (3.0 - 2.0 * u)
        h11 = u * u * (u - 1.0)
        return [h00 * a + h10 * da + h01 * b + h11 * db for a, da, b, db in zip(y0, d0, y1, d1)]

    def sample(self, t: FloatArray) -> FloatArray:
        tc = np.clip(t, 0.0, self.t_end)
        x = tc / self.h
        k = np.minimum(x.astype(np.int64), self.n - 2)
        u = (x - k)[:, None]
        y0, y1 = self.y[k], self.y[k + 1]
        if self.hdy is None:
            out: FloatArray = y0 + u * (y1 - y0)
        else:
            um = 1.0 - u
            out = (
                (1.0 + 2.0 * u) * um * um * y0
                + u * um * um * self.hdy[k]
                + u * u * (3.0 - 2.0 * u) * y1
                + u * u * (u - 1.0) * self.hdy[k + 1]
            )
        return out


_LORENZ_SIGMA = 10.0
_LORENZ_RHO = 28.0
_LORENZ_BETA = 8.0 / 3.0
_CHAOTIC_PHASES: Vec6 = (25.0, 45.0, 65.0, 10.0, 30.0, 50.0)
_CHAOTIC_A0: Vec6 = (-6.0, -5.0, 22.0, -10.0, -12.0, 24.0)


def _lorenz_pair(a: FloatArray, time_scale: float) -> FloatArray:
    """Two independent Lorenz systems (eq. 5.110a-c), time-scaled: a' = 0.15 f(a)."""
    out = np.empty_like(a)
    for j in (0, 3):
        x, y, z = a[j], a[j + 1], a[j + 2]
        out[j] = time_scale * _LORENZ_SIGMA * (y - x)  # 5.110a
        out[j + 1] = time_scale * (_LORENZ_RHO * x - x * z - y)  # 5.110b
        out[j + 2] = time_scale * (x * y - _LORENZ_BETA * z)  # 5.110c
    return out


@dataclass(frozen=True)
class Chaotic:
    """Eq. 5.109-5.110: d_i = k a_i(t) sin(omega t - phi_i), k = 0.01, omega = 0.5 rad/s, where
    a_1..a_3 (-> x, y, z) and a_4..a_6 (-> roll, pitch, yaw) are two independent Lorenz systems
    (sigma 10, rho 28, beta 8/3, time scale 0.15) from a(0) = [-6, -5, 22, -10, -12, 24].

    ``variant=1`` (Chaotic 1): phases phi = [25, 45, 65, 10, 30, 50] read in radians
    (docs/design/control.md). ``variant=2`` (Chaotic 2): the thesis prints it as an exact copy of
    Chaotic 1
    (section 5.8.3, eq. 5.111-5.112) although its Table 5.2 differs; we define it as the same
    printed numbers with the phases read in DEGREES. ``phases_rad`` overrides either.

    The Lorenz systems are integrated once (DOP853, rtol = atol = 1e-10) over
    [0, horizon_s + 1] and tabulated every ``grid_s`` with their exact slopes; evaluation is
    cubic Hermite (error far below 1e-9 m/s^2). Beyond the table the amplitudes a_i hold their
    last values.
    """

    variant: int = 1
    horizon_s: float = 200.0
    k: float = 0.01
    omega_rad_s: float = 0.5
    phases_rad: Vec6 | None = None
    a0: Vec6 = _CHAOTIC_A0
    time_scale: float = 0.15
    grid_s: float = 0.01
    _table: _Table = field(init=False, repr=False, compare=False)
    _phases: Vec6 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.variant not in (1, 2):
            raise ValueError(f"Chaotic.variant: must be 1 or 2, got {self.variant}")
        if not (math.isfinite(self.horizon_s) and self.horizon_s > 0.0):
            raise ValueError(f"Chaotic.horizon_s: must be finite and > 0, got {self.horizon_s}")
        if not (0.0 < self.grid_s <= 0.1):
            raise ValueError(f"Chaotic.grid_s: must be in (0, 0.1], got {self.grid_s}")
        if self.phases_rad is not None:
            phases = _vec6(self.phases_rad, "Chaotic.phases_rad")
        elif self.variant == 1:
            phases = _CHAOTIC_PHASES
        else:
            phases = _vec6([math.radians(p) for p in _CHAOTIC_PHASES], "phases")
        object.__setattr__(self, "_phases", phases)
        a0 = np.asarray(_vec6(self.a0, "Chaotic.a0"))
        n = math.ceil((self.horizon_s + 1.0) / self.grid_s) + 1
        grid = np.arange(n) * self.grid_s
        ts = self.time_scale
        # imported here: scipy.integrate costs ~0.5 s at start-up and only Chaotic needs it
        from scipy.integrate import solve_ivp

        sol = solve_ivp(
            lambda _t, a: _lorenz_pair(a, ts),
            (0.0, float(grid[-1])),
            a0,
            method="DOP853",
            t_eval=grid,
            rtol=1e-10,
            atol=1e-10,
        )
        if not sol.success:  # pragma: no cover - DOP853 on Lorenz does not fail
            raise ValueError(f"Chaotic: Lorenz integration failed: {sol.message}")
        y = np.ascontiguousarray(sol.y.T)
        dy = np.ascontiguousarray(_lorenz_pair(y.T, ts).T)  # exact slopes at the grid points
        object.__setattr__(self, "_table", _Table(self.grid_s, y, dy))

    def amplitudes(self, t: float) -> Vec6:
        """a_1..a_6 at time t (the Lorenz states)."""
        return _vec6(self._table.at(t), "a")

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        a = self._table.at(t)
        k, w, ph = self.k, self.omega_rad_s, self._phases
        wt = w * t
        return (
            (
                k * a[0] * math.sin(wt - ph[0]),  # eq. 5.109
                k * a[1] * math.sin(wt - ph[1]),
                k * a[2] * math.sin(wt - ph[2]),
            ),
            (
                k * a[3] * math.sin(wt - ph[3]),
                k * a[4] * math.sin(wt - ph[4]),
                k * a[5] * math.sin(wt - ph[5]),
            ),
        )

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        tt = as_times(t)
        a = self._table.sample(tt)
        phase = self.omega_rad_s * tt[:, None] - np.asarray(self._phases)
        out: FloatArray = self.k * a * np.sin(phase)  # eq. 5.109
        return out


@dataclass(frozen=True)
class Turbulence:
    """Seeded random turbulence (an extra, not in the thesis): every channel an independent
    Ornstein-Uhlenbeck process (the first-order Dryden-like shaping of white noise) with
    standard deviations ``sigma_p`` (m/s^2) and ``sigma_euler`` (rad/s^2) and correlation time
    ``correlation_s``: x' = -x / tau + sigma sqrt(2 / tau) w.

    Drawn once, exactly discretised on a grid of min(0.01, tau / 10) s over
    [0, horizon_s + 1] from its stationary distribution, then interpolated linearly; beyond the
    grid it holds its last value. The same seed gives the same turbulence.
    """

    sigma_p: Vec3 = (0.3, 0.3, 0.15)
    sigma_euler: Vec3 = (0.0, 0.0, 0.0)
    correlation_s: float = 1.0
    seed: int = 0
    horizon_s: float = 200.0
    _table: _Table = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        sig = np.asarray([*self.sigma_p, *self.sigma_euler], dtype=np.float64)
        if sig.shape != (6,) or not np.all(np.isfinite(sig)) or np.any(sig < 0.0):
            raise ValueError(
                f"Turbulence.sigma_p/sigma_euler: need 3 + 3 finite values >= 0, got "
                f"{self.sigma_p}, {self.sigma_euler}"
            )
        tau = self.correlation_s
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f"Turbulence.correlation_s: must be > 0, got {tau}")
        if not (math.isfinite(self.horizon_s) and self.horizon_s > 0.0):
            raise ValueError(f"Turbulence.horizon_s: must be finite and > 0, got {self.horizon_s}")
        h = min(0.01, tau / 10.0)
        n = math.ceil((self.horizon_s + 1.0) / h) + 1
        rng = np.random.default_rng(self.seed)
        noise = rng.standard_normal((n, 6))
        phi = math.exp(-h / tau)
        q = math.sqrt(1.0 - phi * phi)
        # exact OU discretisation x_k+1 = phi x_k + sigma sqrt(1 - phi^2) n_k, from the
        # stationary start x_0 = sigma n_0 (a first-order recursive filter over the noise)
        step = sig * q * noise
        step[0] = sig * noise[0]
        from scipy.signal import lfilter  # here: ~0.6 s to import, only Turbulence needs it

        y = np.asarray(lfilter([1.0], [1.0, -phi], step, axis=0), dtype=np.float64)
        object.__setattr__(self, "_table", _Table(h, y, None))

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        d = self._table.at(t)
        return (d[0], d[1], d[2]), (d[3], d[4], d[5])

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        return self._table.sample(as_times(t))


# --- composition ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scaled:
    """``factor`` times another disturbance."""

    inner: Disturbance
    factor: float

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        (a, b, c), (d, e, f) = self.inner.at(t)
        s = self.factor
        return (s * a, s * b, s * c), (s * d, s * e, s * f)

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        out: FloatArray = self.factor * self.inner.sample(t)
        return out


@dataclass(frozen=True)
class Sum:
    """The sum of several disturbances."""

    parts: tuple[Disturbance, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "parts", tuple(self.parts))

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        x = y = z = r = p = w = 0.0
        for part in self.parts:
            (a, b, c), (d, e, f) = part.at(t)
            x += a
            y += b
            z += c
            r += d
            p += e
            w += f
        return (x, y, z), (r, p, w)

    def sample(self, t: npt.ArrayLike) -> FloatArray:
        tt = as_times(t)
        out = np.zeros((tt.shape[0], 6))
        for part in self.parts:
            out += part.sample(tt)
        return out


# --- building from a spec (parsed YAML) -----------------------------------------------------------

DISTURBANCE_TYPES: tuple[str, ...] = (
    "zero",
    "gust",
    "chaotic",
    "linear",
    "constant",
    "turbulence",
    "sum",
)

_ALLOWED: dict[str, tuple[str, ...]] = {
    "zero": (),
    "gust": (),
    "chaotic": ("variant", "k", "omega_rad_s", "phases_rad", "a0"),
    "linear": ("k",),
    "constant": ("c",),
    "turbulence": ("sigma_p", "sigma_euler", "correlation_s", "seed"),
    "sum": ("parts",),
}


def _build(
    m: Mapping[str, object], mass_kg: float, horizon_s: float, seed: int | None, where: str
) -> Disturbance:
    kind = get_str(m, "type", where, choices=DISTURBANCE_TYPES)
    check_keys(m, ("type", "scale", *_ALLOWED[kind]), where)
    scale = get_float(m, "scale", where, default=1.0)
    out: Disturbance
    if kind == "zero":
        out = Zero()
    elif kind == "gust":
        out = Gust(mass_kg)
    elif kind == "chaotic":
        variant = get_int(m, "variant", where, default=1, min=1, max=2)
        phases = (
            _vec6(get_floats(m, "phases_rad", where, 6), "phases_rad")
            if "phases_rad" in m
            else None
        )
        out = Chaotic(
            variant=1 if variant is None else variant,
            horizon_s=horizon_s,
            k=get_float(m, "k", where, default=0.01),
            omega_rad_s=get_float(m, "omega_rad_s", where, default=0.5),
            phases_rad=phases,
            a0=_vec6(get_floats(m, "a0", where, 6, default=_CHAOTIC_A0), "a0"),
        )
    elif kind == "linear":
        out = Linear(_vec6(get_floats(m, "k", where, 6, default=Linear().k), "k"))
    elif kind == "constant":
        out = Constant(_vec6(get_floats(m, "c", where, 6, default=Constant().c), "c"))
    elif kind == "turbulence":
        sp = get_floats(m, "sigma_p", where, 3, min=0.0, allow_scalar=True)
        se = get_floats(m, "sigma_euler", where, 3, default=ZERO3, min=0.0, allow_scalar=True)
        own_seed = get_int(m, "seed", where, default=None, min=0)
        out = Turbulence(
            sigma_p=(sp[0], sp[1], sp[2]),
            sigma_euler=(se[0], se[1], se[2]),
            correlation_s=get_float(m, "correlation_s", where, default=1.0, gt=0.0),
            seed=own_seed if own_seed is not None else (seed if seed is not None else 0),
            horizon_s=horizon_s,
        )
    else:  # sum: part i draws with seed + i so that two turbulence parts differ
        raw = get_list(m, "parts", where, min_len=1)
        parts = []
        for i, item in enumerate(raw):
            pw = join(join(where, "parts"), i)
            part_seed = None if seed is None else seed + i
            parts.append(_build(as_mapping(item, pw), mass_kg, horizon_s, part_seed, pw))
        out = Sum(tuple(parts))
    return out if scale == 1.0 else Scaled(out, scale)


def make_disturbance(
    spec: Mapping[str, Any],
    mass_kg: float,
    horizon_s: float,
    seed: int | None = None,
    where: str = "disturbance",
) -> Disturbance:
    """Build a disturbance from a parsed-YAML mapping: ``{type: gust}``,
    ``{type: chaotic, variant: 1}``, ``{type: linear}``, ``{type: constant, c: [...]}``,
    ``{type: turbulence, sigma_p: 0.3, correlation_s: 1.0}``, ``{type: sum, parts: [...]}``,
    each with an optional ``scale`` factor. ``mass_kg`` turns the gust's forces into
    accelerations; tabulated models cover [0, horizon_s]; ``seed`` seeds turbulence that has
    no ``seed`` of its own. Raises :class:`offboard.core.spec.SpecError` (a ``ValueError``)
    naming the key."""
    if not (math.isfinite(mass_kg) and mass_kg > 0.0):
        raise SpecError(where, f"mass_kg must be > 0, got {mass_kg}")
    if not (math.isfinite(horizon_s) and horizon_s > 0.0):
        raise SpecError(where, f"horizon_s must be finite and > 0, got {horizon_s}")
    try:
        return _build(as_mapping(spec, where), mass_kg, horizon_s, seed, where)
    except SpecError:
        raise
    except ValueError as exc:
        raise SpecError(where, str(exc)) from None
