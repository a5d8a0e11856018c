"""Stability of the periodic gait: the apex-to-apex return map of the closed loop.

A scenario's gait at its final setpoints (every schedule entry applied, then any
extra overrides) is a fixed point z* = F(z*) of the TOP-to-TOP return map F of the
*closed loop*: the physics core (:class:`hopper_sim.physics.sim.Simulator`) and the
controller core (:class:`hopper_control.controller.HopperController`) driven tick by
tick exactly as :func:`hopper_sim.run.runner.run` drives them (the sensed sample
through the message conversions, the command held over the tick).  Its Jacobian's
eigenvalues are the Floquet multipliers of the gait: a small error is multiplied
by them from one hop to the next.

Coordinates (why these)
-----------------------
TOP is the section: the apex of the body CG in flight, dy2 = 0.  There the
physics state (:class:`hopper_sim.model.state.State`) is

* ``y0, theta1, theta2, w, dx0, dtheta1, dtheta2, dw``: free, kept.
* ``dy0``: dropped, because dy2 = 0 *defines* TOP and fixes dy0 given the others
  (``dy2 = dy0 + dw cos th1 - w sin th1 th1' - r2 sin th2 th2'``, linear in dy0).
* ``x0``: dropped, because the closed loop is invariant under horizontal
  translation -- unless eq. (23) position control is on, when the body position
  ``x2`` is kept instead (the setpoint depends on it).
* ``x_td``: dropped: the ground spring's anchor is re-set at every TOUCHDOWN, so
  in flight it matters not at all.  ``contact`` is False, ``spring`` follows from w
  and chi, ``t`` is dropped (the loop is autonomous at fixed setpoints; the
  controller uses time differences only).
* ``chi, dchi``: the actuator has finished retracting before TOP in the paper's
  gaits (target chi_min, reached); then they are constants, held at their values,
  and enter only as the planned trajectory they fix.  If the actuator is still
  moving at the settled TOP they are kept as coordinates.

plus the controller's memory carried across TOP
(:meth:`~hopper_control.controller.HopperController.hop_memory`):

* ``T_st``: the stance time measured on the last hop (eqs. 24-28), methods 2, 3.
  Method 1 never reads it, so it is not a coordinate there.
* ``theta2_d`` and ``th2_mean`` (the mean body angle sampled since LIFT-OFF) when
  theta2_d is adapted per hop (method 3's eq. 29 rule, ``attitude_adapt``, or
  ``theta2_d_adapt``): the adaptation at LIFT-OFF uses both.
* ``chi_cmd`` only when the leg is retracted at TOUCHDOWN (then the target at TOP
  is the last thrust length).

Everything else the controller holds is set at TOUCHDOWN before it is used, or
recomputed every tick.

The sampled loop and its section
--------------------------------
The controller runs on the 1 kHz tick, so the loop is a sampled-data system:
events are sensed on the first tick after them and T_st is a whole number of
ticks.  To keep the map continuous in z, each evaluation starts its tick grid at
the apex, and the next apex is found inside the tick before the sensed TOP by
integrating that tick's fraction to dy2 = 0 (``ReturnMap._at_apex``).  The
T_st carried to the next hop is the stance time between the integrator's located
TOUCHDOWN and LIFT-OFF events (``ReturnMap.located_t_st``): the controller's own
is the same time rounded to ticks, a staircase in z whose finite differences are
either 0 or a tick over the step.  The remaining tick rounding (an event sensed a
tick later as it moves across a tick boundary; T_st rounded in the flight ticks
before TOP) still makes F piecewise smooth with jumps of a few 1e-4 at the 1 kHz
tick -- as large as the differences a 1e-3 step makes.  So the analysis runs the
same loop at a 10 kHz tick (``ANALYSIS_TICK``, unless ``integrator.rate_hz`` is
given), where the multipliers agree across steps of 1e-2 to 1e-3 (the step-size
study reported with them) and predict the decay of an ordinary 1 kHz run
(test/test_stability.py).  Two limits of that: the height-control multiplier
(~ -0.45 hopping in place) moves by up to 0.1 with the step, because the thrust is
computed on the tick after BOTTOM; and at 2 m/s (Fig. 13's top speed) the
retraction commanded on the tick after LIFT-OFF changes how the leg rings on its
stop, jumps of ~4e-3 m/s in z every ~2e-3 of input even at 10 kHz, so there the
study needs ``--set integrator.rate_hz=100000``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopper_control.controller import HopperController
from hopper_control.params import ControllerParams
from hopper_control.sensing import Sensed
from hopper_sim.model.conventions import ControllerPhase
from hopper_sim.model.params import SimParams
from hopper_sim.model.state import State
from hopper_sim.physics import integrator as ig
from hopper_sim.physics.sim import COL, SimulationDiverged, Simulator
from hopper_sim.run.scenario import Scenario, split_overrides
from hopper_sim.run.wire import sensed_from_row

SAFE = int(ControllerPhase.SAFE)
PHYSICS = ("y0", "theta1", "theta2", "w", "dx0", "dtheta1", "dtheta2", "dw")
#: finite-difference scale of each coordinate (its step is h times this): a tenth of
#: a second for T_st keeps its steps near the size of the others' effects
SCALE = {"T_st": 0.1}
#: the default step-size study (relative steps h) and the step reported
STEPS = (1e-2, 3e-3, 1e-3)
STEP = 3e-3
#: the tick the analysis runs the loop at unless told (module doc: the 1 kHz tick's
#: event rounding is a noise of a few 1e-4 in F, the finite differences need it 10x
#: smaller; test_stability checks the multipliers against an ordinary 1 kHz run)
ANALYSIS_TICK = {"integrator.rate_hz": 10000.0, "integrator.substeps": 1}
MAX_HOP_S = 4.0      # no TOP within this: the map is undefined (fell, or stopped)
APEX_ITERATIONS, APEX_DY2_TOL = 40, 1e-11     # apex: Illinois on dy2 [m/s]
#: the actuator counts as at rest at TOP within these
CHI_REST_TOL, DCHI_REST_TOL = 1e-9, 1e-9


class StabilityError(RuntimeError):
    """The return map cannot be evaluated (a fall, no TOP) or has no fixed point."""


def final_setup(sc: Scenario, overrides: dict[str, Any] | None = None
                ) -> tuple[SimParams, ControllerParams]:
    """The scenario's parameters with every schedule entry applied in order, then
    ``overrides`` on top (so ``control.speed=1.0`` studies the 1 m/s gait of a
    scenario that ends at rest)."""
    sim, ctl = sc.sim, sc.control
    for changes in [e.changes for e in sc.schedule] + [overrides or {}]:
        sim_o, ctl_o = split_overrides(changes)
        if sim_o:
            sim = sim.with_overrides(sim_o)
        if ctl_o:
            ctl = ctl.replace(**ctl_o)
    return sim, ctl


class ReturnMap:
    """F: z at one TOP -> z at the next TOP, for fixed parameters.

    ``names`` are the coordinates (module doc); ``const`` holds the dropped ones
    that are constant at the gait (chi, dchi at rest, the sample count of th2_mean).
    """

    def __init__(self, sim: SimParams, ctl: ControllerParams):
        self.sim_params = sim
        self.ctl_params = ctl
        self.model = sim.model
        names = list(PHYSICS)
        if ctl.position_control:
            names.insert(0, "x2")
        if ctl.method != 1:
            names.append("T_st")
        gain = ctl.attitude_adapt if ctl.method == 3 else ctl.theta2_d_adapt
        self.adapts = gain > 0.0
        if self.adapts:
            names += ["theta2_d", "th2_mean"]
        if ctl.retract == "touchdown":
            names.append("chi_cmd")
        self.names: list[str] = names
        self.const: dict[str, float] = {"chi": sim.actuator.chi_min, "dchi": 0.0,
                                        "th2_n": 0.0}
        self.evaluations = 0
        #: carry the stance time between the located TOUCHDOWN and LIFT-OFF events
        #: rather than the controller's whole number of ticks (module doc)
        self.located_t_st = True
        self._sub = Simulator(sim)          # for the apex inside a tick

    # --- one evaluation -------------------------------------------------------------
    @property
    def scale(self) -> np.ndarray:
        return np.array([SCALE.get(n, 1.0) for n in self.names])

    def _state(self, v: dict[str, float]) -> State:
        m = self.model
        th1, th2, w = v["theta1"], v["theta2"], v["w"]
        # dy2 = 0 at TOP fixes dy0 (State.body_velocity)
        dy0 = -(v["dw"] * math.cos(th1) - w * math.sin(th1) * v["dtheta1"]
                - m.r2 * math.sin(th2) * v["dtheta2"])
        x0 = v["x2"] - w * math.sin(th1) - m.r2 * math.sin(th2) if "x2" in v else 0.0
        return State(x0=x0, y0=v["y0"], theta1=th1, theta2=th2, w=w, dx0=v["dx0"], dy0=dy0,
                     dtheta1=v["dtheta1"], dtheta2=v["dtheta2"], dw=v["dw"], chi=v["chi"],
                     dchi=v["dchi"], x_td=x0, contact=False, t=0.0)

    def values(self, z: np.ndarray) -> dict[str, float]:
        v = dict(self.const)
        v.update(zip(self.names, (float(x) for x in z)))
        return v

    def start(self, z: np.ndarray) -> tuple[Simulator, HopperController]:
        """Simulator and controller at the TOP that z names, the tick grid from it."""
        v = self.values(z)
        sim = Simulator(self.sim_params)
        sim.reset(self._state(v))
        ctl = HopperController(self.ctl_params, self.model, self.sim_params.actuator)
        n = int(round(v["th2_n"]))
        ctl.resume_at_top(v.get("T_st", ctl.T_st),
                          v.get("theta2_d", self.ctl_params.theta2_d),
                          v.get("th2_mean", 0.0) * n, n, v.get("chi_cmd"))
        return sim, ctl

    def __call__(self, z: np.ndarray) -> np.ndarray:
        sim, ctl = self.start(z)
        return self.next_top(sim, ctl)[0]

    def next_top(self, sim: Simulator, ctl: HopperController
                 ) -> tuple[np.ndarray, dict[str, float]]:
        """Run the closed loop to the next sensed TOP after a LIFT-OFF; z there.

        Returns (z, all values at the apex including the constants' measured values).
        """
        self.evaluations += 1
        rate = self.sim_params.integrator.rate_hz
        n = int(MAX_HOP_S * rate)
        rec = np.empty((n + 1, ig.R_SIZE))
        sim.record_into(rec, 0)
        sensed = Sensed()
        hops0 = ctl.hops
        cmd = (0.0, self.sim_params.actuator.chi_min)
        update, step = ctl.update, sim.step_record
        t_ev = {"touchdown": 0.0, "lift-off": 0.0}   # located times of the last events
        t_td = 0.0
        t_st = None                                  # located stance time (module doc)
        for i in range(n):
            T_prev = ctl.T_st
            tau, chi = update(sensed_from_row(rec[i].tolist(), sensed))
            ev = ctl.last_event
            if ctl.phase == SAFE:
                raise StabilityError(f"the hopper fell (t = {rec[i, COL.t]:.3f} s into the hop)")
            if ev == "touchdown":
                t_td = t_ev["touchdown"]
            elif ev == "liftoff" and ctl.T_st != T_prev:
                t_st = t_ev["lift-off"] - t_td
            elif ev == "top" and ctl.hops > hops0 and i > 0:
                return self._at_apex(rec[i - 1], rec[i], cmd, ctl, sim.dt, t_st)
            cmd = (tau, chi)
            try:
                nev = step(tau, chi, rec, i + 1)
            except SimulationDiverged as exc:
                raise StabilityError(f"the simulation diverged: {exc.reason} at "
                                     f"t = {exc.t:.3f} s into the hop") from exc
            if nev:
                for e in sim.last_events(nev):
                    if e.kind in t_ev:
                        t_ev[e.kind] = e.t
        raise StabilityError(f"no TOP within {MAX_HOP_S} s")

    def _at_apex(self, r0: np.ndarray, r1: np.ndarray, cmd: tuple[float, float],
                 ctl: HopperController, dt: float, t_st: float | None
                 ) -> tuple[np.ndarray, dict[str, float]]:
        """z at the apex between tick rows r0 (dy2 >= 0) and r1 (dy2 < 0).

        The apex is found by integrating from r0 under the command ``cmd`` held over
        that tick (:meth:`Simulator.advance`), the fraction of the tick by the Illinois
        method on dy2: interpolating between the ticks is not enough while the leg
        rings on its stop (K_L2, a 20 ms period) at TOP, as it does at 2 m/s.
        """
        st = State(x0=r0[COL.x0], y0=r0[COL.y0], theta1=r0[COL.theta1],
                   theta2=r0[COL.theta2], w=r0[COL.w], dx0=r0[COL.dx0], dy0=r0[COL.dy0],
                   dtheta1=r0[COL.dtheta1], dtheta2=r0[COL.dtheta2], dw=r0[COL.dw],
                   chi=r0[COL.chi], dchi=r0[COL.dchi], x_td=r0[COL.x0], contact=False,
                   t=r0[COL.t])
        sub = self._sub

        if r0[COL.contact] or r0[COL.y0] < 0.0:
            raise StabilityError("TOP sensed on the tick after LIFT-OFF: no flight to "
                                 "place an apex in")

        def at(f: float) -> np.ndarray:
            sub.reset(st)
            try:
                sub.advance(cmd[0], cmd[1], f * dt)
            except SimulationDiverged as exc:
                raise StabilityError(f"the simulation diverged: {exc.reason}") from exc
            return sub.record_row().copy()

        a, fa, b, fb = 0.0, float(r0[COL.dy2]), 1.0, float(r1[COL.dy2])
        row = r1
        side = 0
        for _ in range(APEX_ITERATIONS):
            c = b - fb * (b - a) / (fb - fa)
            row = at(c)
            fc = float(row[COL.dy2])
            if abs(fc) < APEX_DY2_TOL:
                break
            if fc * fb < 0.0:
                a, fa = b, fb
                side = 0
            else:
                side += 1
                if side > 1:
                    fa *= 0.5               # Illinois: do not let one end stick
            b, fb = c, fc
        v = {name: float(row[COL[name]]) for name in
             ("y0", "theta1", "theta2", "w", "x2", "chi", "dx0", "dtheta1", "dtheta2", "dw",
              "dchi")}
        mem = ctl.hop_memory()
        # the th2 sum holds the sample of the tick that sensed TOP, after the apex
        n = mem["th2_n"] - 1.0
        v.update(T_st=mem["T_st"] if t_st is None or not self.located_t_st else t_st,
                 theta2_d=mem["theta2_d"], chi_cmd=mem["chi_cmd"], th2_n=n,
                 th2_mean=(mem["th2_sum"] - r1[COL.theta2]) / n if n > 0 else 0.0)
        return np.array([v[k] for k in self.names]), v

    # --- settling -----------------------------------------------------------------------
    def settle(self, state: State, hops: int = 40, tol: float = 1e-6
               ) -> tuple[np.ndarray, list[float]]:
        """Run from ``state`` (a fresh controller) hop by hop until z repeats.

        Returns z and the step |z_k+1 - z_k| (scaled) of each hop.  Sets the
        constants (chi, dchi at rest, the th2 sample count) from the settled TOP,
        and adds chi, dchi as coordinates when the actuator still moves there.
        """
        sim = Simulator(self.sim_params)
        sim.reset(state)
        ctl = HopperController(self.ctl_params, self.model, self.sim_params.actuator)
        z_prev, steps = None, []
        v: dict[str, float] = {}
        for _ in range(hops):
            z, v = self.next_top(sim, ctl)
            if z_prev is not None:
                steps.append(float(np.max(np.abs(z - z_prev) / self.scale)))
                if steps[-1] < tol:
                    break
            z_prev = z
        self.const["th2_n"] = float(v["th2_n"])
        moving = abs(v["chi"] - self.sim_params.actuator.chi_min) > CHI_REST_TOL or \
            abs(v["dchi"]) > DCHI_REST_TOL
        if moving and "chi" not in self.names:
            self.names += ["chi", "dchi"]
        return np.array([v[k] for k in self.names]), steps

    # --- derivatives -------------------------------------------------------------------
    def jacobian(self, z: np.ndarray, h: float = STEP) -> np.ndarray:
        """dF/dz by central differences, coordinate i stepped by h * SCALE[i]."""
        n = len(z)
        J = np.empty((n, n))
        hs = h * self.scale
        for i in range(n):
            e = np.zeros(n)
            e[i] = hs[i]
            J[:, i] = (self(z + e) - self(z - e)) / (2.0 * hs[i])
        return J


@dataclass
class Stability:
    names: list[str]
    fixed_point: np.ndarray
    residual: float                   #: max |F(z*) - z*| (scaled) at the reported point
    jacobian: np.ndarray
    multipliers: np.ndarray
    step: float
    study: dict[float, np.ndarray] = field(default_factory=dict)   #: h -> multipliers
    settle_steps: list[float] = field(default_factory=list)
    newton: list[float] = field(default_factory=list)              #: residual per iteration
    const: dict[str, float] = field(default_factory=dict)
    evaluations: int = 0
    setup: dict[str, Any] = field(default_factory=dict)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.multipliers)))

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def dominant(self) -> int:
        return int(np.argmax(np.abs(self.multipliers)))

    def dominant_mode(self) -> dict[str, Any]:
        """Dominant multiplier and its eigenvector (largest component +1, per coordinate)."""
        w, V = np.linalg.eig(self.jacobian)
        k = int(np.argmax(np.abs(w)))
        vec = V[:, k] / V[np.argmax(np.abs(V[:, k])), k]
        order = np.argsort(-np.abs(vec))
        return {"multiplier": [float(w[k].real), float(w[k].imag)],
                "real": bool(abs(w[k].imag) < 1e-9),
                "vector": {self.names[i]: [float(vec[i].real), float(vec[i].imag)]
                           for i in order},
                "largest": [self.names[i] for i in order[:3]]}

    def hops_to_1_percent(self) -> float:
        r = self.spectral_radius
        return math.log(0.01) / math.log(r) if 0.0 < r < 1.0 else float("inf")

    def to_json(self) -> dict[str, Any]:
        def cpl(arr):
            return [[float(x.real), float(x.imag)] for x in arr]
        order = np.argsort(-np.abs(self.multipliers))
        return {
            "setup": self.setup,
            "coordinates": list(self.names),
            "fixed_point": {n: float(x) for n, x in zip(self.names, self.fixed_point)},
            "constants": dict(self.const),
            "residual": self.residual,
            "multipliers": cpl(self.multipliers[order]),
            "spectral_radius": self.spectral_radius,
            "per_hop_decay": self.spectral_radius,
            "hops_to_1_percent": self.hops_to_1_percent(),
            "stable": self.stable,
            "dominant_mode": self.dominant_mode(),
            "step": self.step,
            "step_study": {f"{h:g}": {"multipliers": cpl(m[np.argsort(-np.abs(m))]),
                                      "spectral_radius": float(np.max(np.abs(m)))}
                           for h, m in self.study.items()},
            "settle_steps": self.settle_steps,
            "newton_residuals": self.newton,
            "map_evaluations": self.evaluations,
        }


def fixed_point(F: ReturnMap, z: np.ndarray, iterations: int = 4, tol: float = 1e-7,
                h: float = STEP) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Newton on F(z) - z = 0 from z; returns (z*, J at z*, residual per iterate).

    Stops at ``tol`` (scaled); J is the one computed at the returned point.
    """
    res: list[float] = []
    scale = F.scale
    J = None
    for _ in range(iterations + 1):
        r = F(z) - z
        res.append(float(np.max(np.abs(r) / scale)))
        J = F.jacobian(z, h)
        if res[-1] < tol or len(res) > iterations:
            break
        # least squares: a multiplier of exactly 1 (a neutral direction, e.g. x2 with
        # K_pos = 0) makes J - I singular; the minimum-norm step leaves it alone
        z = z - np.linalg.lstsq(J - np.eye(len(z)), r, rcond=1e-10)[0]
    return z, J, res


def analyse(sc: Scenario, overrides: dict[str, Any] | None = None,
            steps: tuple[float, ...] = STEPS, step: float = STEP, settle_hops: int = 40,
            newton_iterations: int = 3, start: State | None = None) -> Stability:
    """Fixed point, multipliers and the step-size study of a scenario's final gait.

    Settles from ``start`` (default: upright at rest -- exactly symmetric, so a
    gait in place is reached even where it is horizontally unstable), then Newton.
    """
    overrides = dict(overrides or {})
    if "integrator.rate_hz" not in overrides:
        overrides.update(ANALYSIS_TICK)
    sim_p, ctl_p = final_setup(sc, overrides)
    F = ReturnMap(sim_p, ctl_p)
    st = start if start is not None else Simulator(sim_p).resting_state()
    z0, settle_steps = F.settle(st, settle_hops)
    z, J, res = fixed_point(F, z0, newton_iterations, h=step)
    study = {step: np.linalg.eigvals(J)}
    for h in steps:
        if h not in study:
            study[h] = np.linalg.eigvals(F.jacobian(z, h))
    setup = {"scenario": sc.name, "overrides": dict(overrides or {}),
             "method": ctl_p.method, "speed": ctl_p.speed, "height": ctl_p.height,
             "position_control": ctl_p.position_control,
             "rate_hz": sim_p.integrator.rate_hz}
    return Stability(F.names, z, res[-1], J, np.linalg.eigvals(J), step,
                     dict(sorted(study.items(), reverse=True)), settle_steps, res,
                     dict(F.const), F.evaluations, setup)


def spectral_radius_at(F: ReturnMap, z: np.ndarray, h: float = STEP) -> float:
    """Spectral radius of F's Jacobian at z (a point already fixed)."""
    return float(np.max(np.abs(np.linalg.eigvals(F.jacobian(z, h)))))


@dataclass
class SweepPoint:
    value: float
    multipliers: np.ndarray
    residual: float
    fixed_point: np.ndarray

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.multipliers)))


def sweep(sc: Scenario, key: str, values: list[float], overrides: dict[str, Any] | None = None,
          h: float = STEP, newton_iterations: int = 2, settle_hops: int = 40
          ) -> tuple[list[str], list[SweepPoint]]:
    """Multipliers of the final gait as one parameter ``key`` runs through ``values``.

    Continuation: settle at the first value, then each fixed point is Newton's from
    the last one (a gait in place at speed 0 is the same symmetric hop for every
    horizontal gain, so there Newton stops at once).  Returns (coordinates, points).
    """
    base = dict(overrides or {})
    if "integrator.rate_hz" not in base:
        base.update(ANALYSIS_TICK)
    out: list[SweepPoint] = []
    z = None
    names: list[str] = []
    const: dict[str, float] = {}
    for val in values:
        sim_p, ctl_p = final_setup(sc, {**base, key: val})
        F = ReturnMap(sim_p, ctl_p)
        if z is None:
            z, _ = F.settle(Simulator(sim_p).resting_state(), settle_hops)
            names, const = list(F.names), dict(F.const)
        F.names, F.const = list(names), dict(const)
        try:
            zn, J, res = fixed_point(F, z, newton_iterations, h=h)
        except StabilityError:
            # no gait here (a perturbed hop fell): recorded as NaN, the next value
            # continues from the last fixed point
            out.append(SweepPoint(float(val), np.full(len(z), np.nan), float("nan"), z.copy()))
            continue
        z = zn
        out.append(SweepPoint(float(val), np.linalg.eigvals(J), res[-1], z.copy()))
    return names, out


def crossing(points: list[SweepPoint]) -> list[float]:
    """Parameter values where the spectral radius crosses 1 (linear between points)."""
    xs = []
    for a, b in zip(points[:-1], points[1:]):
        ra, rb = a.spectral_radius - 1.0, b.spectral_radius - 1.0
        if ra == 0.0:
            xs.append(a.value)
        elif ra * rb < 0.0:
            xs.append(a.value + (b.value - a.value) * ra / (ra - rb))
    return xs
