"""The search space of ``offboard tune``: which gains move, within which bounds, and how a point
of the space becomes a :class:`~offboard.core.gains.Gains`.

Every gain stays positive (log-uniform bounds; the one weight, ``att.ff_acc``, is uniform).
With ``structure="critical"`` (the default) the position and attitude pairs keep the thesis'
relation K1 - K2 = 2 (Table 3.2), which is critical damping of the chapter-3 position law
(docs/design/control.md: double pole at -(K1 - 1)): the search moves K2 per axis and K1 = K2 + 2.
With
``structure="free"`` K1 and K2 move independently.

Parameters (``name -> gain``):
- backstepping/bsmc/smc: ``pos.k2.{x,y,z}`` (and ``pos.k1.{x,y,z}`` when free), attitude
  ``att.k2`` (and ``att.k1``) and ``att.a`` (A of the sliding term) shared by roll and pitch,
  ``att.k2.yaw`` (``att.k1.yaw``) and ``att.a.yaw`` for yaw on their own (a yaw torque costs
  h / c = 16 times the rotor-force difference of the same roll torque, eq. 2.38, so yaw is where
  a stiff attitude loop saturates the rotors first), ``att.varsigma`` (the sliding term's
  boundary layer, eq. 3.75: wider chatters less), ``att.filter_rad_s`` (the command filter of
  docs/design/control.md), ``att.ff_acc`` (the weight of that filter's Theta_r'' in the law, 0..1
  uniform;
  1 is eq. 3.74);
- pid: ``pid.pos_p.{xy,z}``, ``pid.vel_p.{xy,z}``, ``pid.vel_i.{xy,z}``, ``pid.vel_d.xy``;
- ndo: ``ndo.l_p``, ``ndo.l_theta``; sto: ``sto.lambda_p``, ``sto.lambda_theta``, ``sto.alpha_p``,
  ``sto.alpha_theta``; kdo: ``kdo.window_s``; none: nothing.

Two refinements (``offboard tune --fix``, ``--around``/``--span``): ``fixed`` holds some of these
at given values (they leave the search and every trial flies them), and ``bounds`` narrows others
(a local search around a gains file: :meth:`SearchSpace.around`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

from offboard.core.gains import Gains

Structure = Literal["critical", "free"]
AXES = ("x", "y", "z")


@dataclass(frozen=True, slots=True)
class Param:
    name: str
    low: float
    high: float
    log: bool = True

    def clip(self, v: float) -> float:
        return min(max(float(v), self.low), self.high)


@dataclass(frozen=True)
class SearchSpace:
    controller: str
    observer: str
    structure: Structure = "critical"
    # (name, value): held out of the search at that value
    fixed: tuple[tuple[str, float], ...] = ()
    # (name, low, high): narrower bounds than the full space's
    bounds: tuple[tuple[str, float, float], ...] = ()

    def __post_init__(self) -> None:
        full = {p.name: p for p in self.all_params}

        def known(what: str, name: str) -> Param:
            if name not in full:
                raise ValueError(f"{what} {name!r}: not searched by {self.controller}/"
                                 f"{self.observer} (choose from {', '.join(full)})")
            return full[name]

        for name, value in self.fixed:
            p = known("fixed gain", name)
            if not (math.isfinite(value) and p.low <= value <= p.high):
                raise ValueError(f"fixed gain {name}: {value!r} is outside [{p.low:g}, {p.high:g}]")
        for name, lo, hi in self.bounds:
            p = known("bounds of", name)
            if not (p.low <= lo < hi <= p.high):
                raise ValueError(f"bounds of {name}: [{lo:g}, {hi:g}] is not a non-empty part "
                                 f"of [{p.low:g}, {p.high:g}]")

    @property
    def params(self) -> tuple[Param, ...]:
        """The searched parameters: :attr:`all_params` less the fixed ones, with their bounds."""
        fixed = dict(self.fixed)
        narrow = {n: (lo, hi) for n, lo, hi in self.bounds}
        return tuple(replace(p, low=narrow[p.name][0], high=narrow[p.name][1])
                     if p.name in narrow else p
                     for p in self.all_params if p.name not in fixed)

    def around(self, center: Mapping[str, float], span: float) -> SearchSpace:
        """This space with each searched parameter narrowed to [c / span, c x span] around its
        value ``c`` in ``center`` (within the full bounds): a local search. A parameter whose
        centre is 0 (a uniform weight) keeps its bounds."""
        if not (math.isfinite(span) and span > 1.0):
            raise ValueError(f"span: must be > 1, got {span!r}")
        out = dict((n, (lo, hi)) for n, lo, hi in self.bounds)
        for p in self.params:
            c = p.clip(center[p.name])
            if c <= 0.0:
                continue
            lo, hi = max(p.low, c / span), min(p.high, c * span)
            if lo < hi:
                out[p.name] = (lo, hi)
        return replace(self, bounds=tuple((n, lo, hi) for n, (lo, hi) in out.items()))

    @property
    def all_params(self) -> tuple[Param, ...]:
        """Every parameter of this controller and observer, with the full bounds."""
        out: list[Param] = []
        c, o = self.controller, self.observer
        if c == "pid":
            for g, lo, hi in (("pos_p", 0.2, 5.0), ("vel_p", 0.5, 10.0), ("vel_i", 0.01, 5.0)):
                out += [Param(f"pid.{g}.xy", lo, hi), Param(f"pid.{g}.z", lo, hi)]
            out.append(Param("pid.vel_d.xy", 0.01, 2.0))
        elif c in ("backstepping", "bsmc", "smc"):
            for a in AXES:
                out.append(Param(f"pos.k2.{a}", 0.01, 20.0))
                if self.structure == "free":
                    out.append(Param(f"pos.k1.{a}", 0.1, 30.0))
            out.append(Param("att.k2", 1.0, 80.0))
            if self.structure == "free":
                out.append(Param("att.k1", 1.0, 80.0))
            out.append(Param("att.a", 0.02, 5.0))
            out.append(Param("att.k2.yaw", 0.3, 80.0))
            if self.structure == "free":
                out.append(Param("att.k1.yaw", 0.3, 80.0))
            out.append(Param("att.a.yaw", 0.01, 5.0))
            out.append(Param("att.varsigma", 0.01, 1.0))
            out.append(Param("att.filter_rad_s", 15.0, 100.0))
            out.append(Param("att.ff_acc", 0.0, 1.0, log=False))
        else:
            raise ValueError(f"controller: unknown {c!r} (backstepping, bsmc, smc, pid)")
        if o == "ndo":
            out += [Param("ndo.l_p", 1.0, 100.0), Param("ndo.l_theta", 1.0, 100.0)]
        elif o == "sto":
            out += [Param("sto.lambda_p", 1.0, 100.0), Param("sto.lambda_theta", 1.0, 100.0),
                    Param("sto.alpha_p", 0.5, 100.0), Param("sto.alpha_theta", 0.5, 100.0)]
        elif o == "kdo":
            out.append(Param("kdo.window_s", 0.03, 0.5))
        elif o != "none":
            raise ValueError(f"observer: unknown {o!r} (none, ndo, sto, kdo)")
        return tuple(out)

    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def to_gains(self, values: Mapping[str, float], base: Gains) -> Gains:
        """``base`` with the searched gains set from ``values`` (all of :attr:`params`)."""
        missing = [n for n in self.names() if n not in values]
        if missing:
            raise ValueError(f"search point: missing {', '.join(missing)}")
        v = {k: float(x) for k, x in values.items()}
        v.update(self.fixed)
        ctl, obs = base.controller, base.observer
        if self.controller == "pid":
            pid = ctl.pid

            def xyz(g: str) -> tuple[float, float, float]:
                return (v[f"pid.{g}.xy"], v[f"pid.{g}.xy"], v[f"pid.{g}.z"])

            vd = (v["pid.vel_d.xy"], v["pid.vel_d.xy"], pid.vel_d[2])
            ctl = replace(ctl, pid=replace(pid, pos_p=xyz("pos_p"), vel_p=xyz("vel_p"),
                                           vel_i=xyz("vel_i"), vel_d=vd))
        else:
            k2 = tuple(v[f"pos.k2.{a}"] for a in AXES)
            if self.structure == "critical":
                k1 = tuple(x + 2.0 for x in k2)
            else:
                k1 = tuple(v[f"pos.k1.{a}"] for a in AXES)
            ak2, yk2 = v["att.k2"], v["att.k2.yaw"]
            if self.structure == "critical":
                ak1, yk1 = ak2 + 2.0, yk2 + 2.0
            else:
                ak1, yk1 = v["att.k1"], v["att.k1.yaw"]
            pos = replace(ctl.position, k1=(k1[0], k1[1], k1[2]), k2=(k2[0], k2[1], k2[2]))
            att = replace(ctl.attitude, k1=(ak1, ak1, yk1), k2=(ak2, ak2, yk2),
                          a=(v["att.a"], v["att.a"], v["att.a.yaw"]), varsigma=v["att.varsigma"],
                          filter_rad_s=v["att.filter_rad_s"], ff_acc=v["att.ff_acc"])
            ctl = replace(ctl, position=pos, attitude=att)
        if self.observer == "ndo":
            obs = replace(obs, ndo=replace(obs.ndo, l_p=v["ndo.l_p"], l_theta=v["ndo.l_theta"]))
        elif self.observer == "sto":
            obs = replace(obs, sto=replace(
                obs.sto, lambda_p=v["sto.lambda_p"], lambda_theta=v["sto.lambda_theta"],
                alpha_p=v["sto.alpha_p"], alpha_theta=v["sto.alpha_theta"]))
        elif self.observer == "kdo":
            obs = replace(obs, kdo=replace(obs.kdo, window_s=v["kdo.window_s"]))
        return Gains(controller=ctl, observer=obs)

    def families(self) -> tuple[str, ...]:
        """Dotted paths of the gain families the search moves (what a tuned file holds)."""
        ctl = (("controller.pid",) if self.controller == "pid"
               else ("controller.position", "controller.attitude"))
        obs = () if self.observer == "none" else (f"observer.{self.observer}",)
        return ctl + obs

    def from_gains(self, g: Gains) -> dict[str, float]:
        """The point of the space nearest to ``g`` (clipped to the bounds): where the search
        starts (trial 0 evaluates it)."""
        c, o = g.controller, g.observer
        raw: dict[str, float] = {}
        if self.controller == "pid":
            for name in ("pos_p", "vel_p", "vel_i"):
                vec = getattr(c.pid, name)
                raw[f"pid.{name}.xy"] = vec[0]
                raw[f"pid.{name}.z"] = vec[2]
            raw["pid.vel_d.xy"] = c.pid.vel_d[0]
        else:
            for i, a in enumerate(AXES):
                raw[f"pos.k2.{a}"] = c.position.k2[i]
                raw[f"pos.k1.{a}"] = c.position.k1[i]
            raw["att.k2"] = c.attitude.k2[0]
            raw["att.k1"] = c.attitude.k1[0]
            raw["att.a"] = c.attitude.a[0]
            raw["att.k2.yaw"] = c.attitude.k2[2]
            raw["att.k1.yaw"] = c.attitude.k1[2]
            raw["att.a.yaw"] = c.attitude.a[2]
            raw["att.varsigma"] = c.attitude.varsigma
            raw["att.filter_rad_s"] = c.attitude.filter_rad_s
            raw["att.ff_acc"] = c.attitude.ff_acc
        raw.update({"ndo.l_p": o.ndo.l_p, "ndo.l_theta": o.ndo.l_theta,
                    "sto.lambda_p": o.sto.lambda_p, "sto.lambda_theta": o.sto.lambda_theta,
                    "sto.alpha_p": o.sto.alpha_p, "sto.alpha_theta": o.sto.alpha_theta,
                    "kdo.window_s": o.kdo.window_s})
        return {p.name: p.clip(raw[p.name]) for p in self.params}

    def suggest(self, trial: Any) -> dict[str, float]:
        """Draw a point through an optuna trial."""
        return {p.name: float(trial.suggest_float(p.name, p.low, p.high, log=p.log))
                for p in self.params}

    def distributions(self) -> dict[str, Any]:
        import optuna

        return {p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log)
                for p in self.params}


def poles_ch3(k1: float, k2: float) -> tuple[complex, complex]:
    """Roots of s^2 + (K1 + K2) s + (1 + K1 K2): the chapter-3 position error dynamics."""
    b, c = k1 + k2, 1.0 + k1 * k2
    disc = complex(b * b - 4.0 * c)
    r = disc**0.5
    return ((-b + r) / 2.0, (-b - r) / 2.0)


def is_finite_point(values: Mapping[str, float]) -> bool:
    return all(math.isfinite(float(x)) for x in values.values())


__all__ = ["AXES", "Param", "SearchSpace", "Structure", "poles_ch3"]
