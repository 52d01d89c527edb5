"""What every trajectory shares: ONE formula per trajectory, evaluated on plain floats for
``at(t)`` (the control rate) and on numpy arrays for ``sample(t)`` (plots, metrics, the
simulator's references).

A trajectory writes ``_eval(o, t)`` once over the operations ``o``: :data:`SCALAR` (``math``
and Python's conditionals) or :data:`VECTOR` (their numpy twins, elementwise). Arithmetic
operators are the same on both, so ``at(t)`` and ``sample(t)`` agree to the rounding of
``sin``/``cos``/``**`` in libm and numpy.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from offboard.core.sampling import FloatArray, as_times
from offboard.core.types import TrajectoryPoint, Vec3

# A float at(t), an array (N,) in sample(t); constants may stay floats in either.
Num = Any
Num3 = tuple[Num, Num, Num]
#: (p, v, a, yaw, yaw_rate, yaw_acc): the fields of TrajectoryPoint, in its order.
Kin = tuple[Num3, Num3, Num3, Num, Num, Num]


@dataclass(frozen=True)
class TrajectorySamples:
    """A trajectory sampled at times ``t`` (N,): p, v, a (N, 3) in L; yaw, its rate and
    acceleration (N,)."""

    t: FloatArray
    p: FloatArray
    v: FloatArray
    a: FloatArray
    yaw: FloatArray
    yaw_rate: FloatArray
    yaw_acc: FloatArray


@runtime_checkable
class Trajectory(Protocol):
    @property
    def duration_s(self) -> float: ...

    def at(self, t: float) -> TrajectoryPoint: ...

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples: ...


class _Scalar:
    """Operations on plain floats (``at``)."""

    cos = staticmethod(math.cos)
    sin = staticmethod(math.sin)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        return lo if x < lo else hi if x > hi else x

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b

    @staticmethod
    def leg(x: float, n_legs: float) -> int:
        """Index of the unit-length leg holding x >= 0 (earlier x: leg 0), capped at n_legs - 1."""
        k = int(x) if x > 0.0 else 0
        return k if k < n_legs else int(n_legs) - 1

    @staticmethod
    def piece(breaks: tuple[float, ...], t: float) -> int:
        """Index k of the interval (b_k, b_k+1] holding t, clipped to the pieces."""
        return min(max(bisect.bisect_left(breaks, t) - 1, 0), len(breaks) - 2)

    @staticmethod
    def take(values: tuple[Any, ...], k: int) -> Any:
        return values[k]

    @staticmethod
    def rows3(points: tuple[Vec3, ...], k: int) -> Num3:
        return points[k]


class _Vector:
    """The same operations, elementwise on numpy arrays (``sample``)."""

    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)
    clip = staticmethod(np.clip)
    where = staticmethod(np.where)

    @staticmethod
    def leg(x: FloatArray, n_legs: float) -> npt.NDArray[np.int64]:
        k = np.floor(np.maximum(x, 0.0))
        if math.isfinite(n_legs):
            k = np.minimum(k, n_legs - 1)
        return k.astype(np.int64)

    @staticmethod
    def piece(breaks: tuple[float, ...], t: FloatArray) -> npt.NDArray[np.int64]:
        k = np.searchsorted(np.asarray(breaks), t, side="left") - 1
        return np.clip(k, 0, len(breaks) - 2)

    @staticmethod
    def take(values: tuple[Any, ...], k: npt.NDArray[np.int64]) -> FloatArray:
        out: FloatArray = np.asarray(values, dtype=np.float64)[k]
        return out

    @staticmethod
    def rows3(points: tuple[Vec3, ...], k: npt.NDArray[np.int64]) -> Num3:
        rows = np.asarray(points, dtype=np.float64)[k]
        return rows[:, 0], rows[:, 1], rows[:, 2]


Ops = type[_Scalar] | type[_Vector]
SCALAR: type[_Scalar] = _Scalar
VECTOR: type[_Vector] = _Vector


class Analytic:
    """A trajectory given by ``_eval(o, t) -> Kin``: ``at`` and ``sample`` both evaluate it."""

    def _eval(self, o: Any, t: Num) -> Kin:
        raise NotImplementedError

    def at(self, t: float) -> TrajectoryPoint:
        return TrajectoryPoint(*self._eval(SCALAR, t))

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = as_times(t)
        n = tt.shape[0]

        def col(x: Num) -> FloatArray:
            return x if isinstance(x, np.ndarray) else np.full(n, float(x))

        p, v, a, yaw, yaw_rate, yaw_acc = self._eval(VECTOR, tt)
        return TrajectorySamples(
            t=tt,
            p=np.stack([col(c) for c in p], 1),
            v=np.stack([col(c) for c in v], 1),
            a=np.stack([col(c) for c in a], 1),
            yaw=col(yaw),
            yaw_rate=col(yaw_rate),
            yaw_acc=col(yaw_acc),
        )


def min_jerk(o: Any, tau: Num) -> tuple[Num, Num, Num]:
    """Quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its first two derivatives, tau clamped
    to [0, 1] (zero velocity and acceleration at both ends)."""
    tau = o.clip(tau, 0.0, 1.0)
    t2 = tau * tau
    u = 1.0 - tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * u * u,
        60.0 * tau * u * (1.0 - 2.0 * tau),
    )


def along(p0: Num3, d: Num3, s: Num, ds: Num, dds: Num) -> tuple[Num3, Num3, Num3]:
    """(p, v, a) of p0 + s d with s' = ds and s'' = dds."""
    return (
        (p0[0] + s * d[0], p0[1] + s * d[1], p0[2] + s * d[2]),
        (ds * d[0], ds * d[1], ds * d[2]),
        (dds * d[0], dds * d[1], dds * d[2]),
    )


def check_vec3(v: Vec3, name: str) -> Vec3:
    out = tuple(float(x) for x in v)
    if len(out) != 3 or not all(math.isfinite(x) for x in out):
        raise ValueError(f"{name}: expected 3 finite numbers, got {v!r}")
    return (out[0], out[1], out[2])


def set_vec3s(obj: object, *names: str) -> None:
    """Check and store (as float 3-tuples) the named fields of a frozen dataclass."""
    for name in names:
        value = check_vec3(getattr(obj, name), f"{type(obj).__name__}.{name}")
        object.__setattr__(obj, name, value)


def check_duration(d: float, name: str, allow_inf: bool = False) -> None:
    if not (d > 0.0) or math.isnan(d) or (math.isinf(d) and not allow_inf):
        kind = "> 0" if allow_inf else "finite and > 0"
        raise ValueError(f"{name}: must be {kind}, got {d}")
