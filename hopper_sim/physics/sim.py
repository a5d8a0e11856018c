"""The simulator object: named state in, one tick at a time or a batch, events out.

This is the pure core the ROS ``sim`` node and the headless runner both drive.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_sim.model.params import ModelParams, SimParams
from hopper_sim.model.state import State
from hopper_sim.physics import dynamics
from hopper_sim.physics import integrator as ig
from hopper_sim.physics.columns import COL, RECORD_COLUMNS  # noqa: F401  (re-exported)
from hopper_sim.physics.dynamics import pack_model

assert len(RECORD_COLUMNS) == ig.R_SIZE


class SimulationDiverged(RuntimeError):
    """The integration produced a non-finite state or an energy beyond the bound."""

    def __init__(self, reason: str, t: float, last_good: State):
        super().__init__(f"simulation diverged at t = {t:.6f} s: {reason}; "
                         f"last good state: {last_good}")
        self.reason = reason
        self.t = t
        self.last_good = last_good


class CommandError(ValueError):
    """A command value the simulator refuses (non-finite)."""


@dataclass(frozen=True)
class Event:
    t: float
    kind: str  # one of integrator.EVENT_NAMES values


class Simulator:
    """Hybrid simulation of the hopper with a zero-order-hold input per tick."""

    def __init__(self, params: SimParams | None = None, state: State | None = None):
        self.params = params or SimParams()
        # one workspace array; Z, P, A, C, ev_t are views into it (see integrator.W_*)
        self._W = np.zeros(ig.W_SIZE)
        self._Z = self._W[ig.W_Z:ig.W_Z + ig.Z_SIZE]
        self._P = self._W[ig.W_P:ig.W_P + ig.N_PARAMS]
        self._A = self._W[ig.W_A:ig.W_A + ig.A_SIZE]
        self._C = self._W[ig.W_CFG:ig.W_CFG + ig.C_SIZE]
        self._ev_t = self._W[ig.W_EVT:ig.W_EVT + ig.MAX_EVENTS]
        self._configure(self.params)
        self._ev_k = np.empty(ig.MAX_EVENTS, dtype=np.int64)
        self._row = np.empty(ig.R_SIZE)
        self._row2d = self._row.reshape(1, ig.R_SIZE)   # the same memory, as step_record's rec
        self.reset(state or self.standing_state())

    def _configure(self, params: SimParams) -> None:
        self.params = params
        self._P[:] = pack_model(params.model)
        a = params.actuator
        self._A[:] = (a.chi_min, a.chi_max, a.accel, a.tau_max)
        ip = params.integrator
        self.dt = ip.dt
        self._C[:] = ig.pack_config(ip)

    def set_params(self, params: SimParams) -> None:
        """Change parameters while running (e.g. the gravity switch-on of Fig. 6).

        The state is kept; a new stroke re-plans the actuator within it.
        """
        if params.integrator != self.params.integrator:
            # a new rate restarts the tick count at the current time
            self._Z[ig.Z_T0] = self._Z[ig.Z_T]
            self._Z[ig.Z_TICKS] = 0.0
        self._configure(params)
        Z = self._Z
        chi, dchi = ig.actuator_eval(Z[ig.Z_PLAN:ig.Z_PLAN + 8], Z[ig.Z_T], self._A)
        ig.actuator_plan(Z[ig.Z_PLAN:ig.Z_PLAN + 8], Z[ig.Z_T], chi, dchi,
                         Z[ig.Z_PLAN + 7], self._A)

    # --- state -----------------------------------------------------------------
    def standing_state(self, drop: float = 0.0) -> State:
        """Upright, actuator at chi_min, leg at spring rest length, foot ``drop`` above ground."""
        m = self.params.model
        chi = self.params.actuator.chi_min
        return State(y0=drop, w=m.k0 + chi, chi=chi, contact=False, spring=True)

    def resting_state(self) -> State:
        """Upright and still in static equilibrium: spring and ground carry the weight."""
        m = self.params.model
        chi = self.params.actuator.chi_min
        y0 = -(m.M1 + m.M2) * m.g / m.K_G
        w = m.k0 + chi - m.M2 * m.g / m.K_L
        return State(y0=y0, w=w, chi=chi, contact=True, spring=True, x_td=0.0)

    def reset(self, state: State) -> None:
        """Start from ``state``; contact and leg law are made consistent with it."""
        values = state.as_dict()
        for k, v in values.items():
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"initial state: {k} = {v} is not finite")
        a = self.params.actuator
        if not a.chi_min <= state.chi <= a.chi_max:
            raise ValueError(f"initial state: chi = {state.chi} m outside the stroke "
                             f"[{a.chi_min}, {a.chi_max}] m")
        Z = self._Z
        Z[:] = 0.0
        Z[ig.Z_Y:ig.Z_Y + 10] = [state.x0, state.y0, state.theta1, state.theta2, state.w,
                                 state.dx0, state.dy0, state.dtheta1, state.dtheta2, state.dw]
        Z[ig.Z_T] = state.t
        Z[ig.Z_T0] = state.t
        Z[ig.Z_CONTACT] = 1.0 if state.y0 < 0.0 else 0.0
        Z[ig.Z_SPRING] = 1.0 if (self.params.model.k0 - state.w + state.chi) > 0.0 else 0.0
        Z[ig.Z_XTD] = state.x_td if state.y0 < 0.0 else state.x0
        ig.actuator_plan(Z[ig.Z_PLAN:ig.Z_PLAN + 8], state.t, state.chi, state.dchi,
                         state.chi, self._A)
        if state.dchi != 0.0:  # a moving actuator comes to rest at its current target
            ig.actuator_plan(Z[ig.Z_PLAN:ig.Z_PLAN + 8], state.t, state.chi, state.dchi,
                             state.chi + state.dchi * abs(state.dchi) / (2 * self._A[2]),
                             self._A)
        ig._finish(Z, 0.0, self._A, self._P, self._C[ig.C_EMAX])
        self._check()

    @property
    def state(self) -> State:
        Z = self._Z
        y = Z[ig.Z_Y:ig.Z_Y + 10]
        return State(x0=y[0], y0=y[1], theta1=y[2], theta2=y[3], w=y[4], dx0=y[5], dy0=y[6],
                     dtheta1=y[7], dtheta2=y[8], dw=y[9], chi=Z[ig.Z_CHI], dchi=Z[ig.Z_DCHI],
                     x_td=Z[ig.Z_XTD], contact=bool(Z[ig.Z_CONTACT]),
                     spring=bool(Z[ig.Z_SPRING]), t=Z[ig.Z_T])

    @property
    def t(self) -> float:
        return float(self._Z[ig.Z_T])

    @property
    def contact(self) -> bool:
        return bool(self._Z[ig.Z_CONTACT])

    @property
    def forces(self) -> tuple[float, float, float]:
        """(F_K, Fx, Fy) at the current state under the last applied input [N]."""
        Z = self._Z
        return float(Z[ig.Z_FK]), float(Z[ig.Z_FX]), float(Z[ig.Z_FY])

    def energy(self) -> float:
        """Total mechanical energy [J] (see hopper_sim.model.energy for the parts)."""
        return float(self._Z[ig.Z_ENERGY])

    def ground_reset_loss(self) -> float:
        """Energy the horizontal ground spring held at the lift-offs so far [J].

        The paper's ground model drops this spring at lift-off and re-anchors it at
        touchdown, so its energy leaves the system there; with all damping off,
        ``energy() + ground_reset_loss()`` is conserved.
        """
        return float(self._Z[ig.Z_ERESET])

    # --- stepping ----------------------------------------------------------------
    def step(self, tau: float = 0.0, chi_cmd: float | None = None,
             push: tuple[float, float] = (0.0, 0.0)) -> list[Event]:
        """Advance one tick with hip torque ``tau`` [N m] and actuator target ``chi_cmd`` [m].

        ``chi_cmd`` None keeps the last target; it is clamped to the stroke (the
        actuator's end stops).  Non-finite commands raise :class:`CommandError`.
        """
        Z = self._Z
        if chi_cmd is None:
            chi_cmd = Z[ig.Z_PLAN + 7]
        if not (math.isfinite(tau) and math.isfinite(chi_cmd)
                and math.isfinite(push[0]) and math.isfinite(push[1])):
            raise CommandError(f"non-finite command tau={tau}, chi={chi_cmd}, push={push}")
        chi_cmd = min(max(chi_cmd, self._A[0]), self._A[1])
        n = ig.tick(Z, self._P, self._A, self._C, float(tau), float(chi_cmd),
                    float(push[0]), float(push[1]), self._ev_t, self._ev_k)
        self._check()
        if n == 0:
            return []
        return [Event(float(self._ev_t[i]), ig.EVENT_NAMES[int(self._ev_k[i])])
                for i in range(n)]

    def step_fast(self, tau: float, chi_cmd: float) -> int:
        """:meth:`step` for trusted finite inputs on hot loops: returns the event count.

        The events of the tick are in :meth:`last_events`.
        """
        n = ig.tick(self._Z, self._P, self._A, self._C, tau,
                    min(max(chi_cmd, self._A[0]), self._A[1]), 0.0, 0.0, self._ev_t, self._ev_k)
        if self._Z[ig.Z_STATUS] != ig.ST_OK:
            self._check()
        return n

    def advance(self, tau: float, chi_cmd: float, duration: float) -> int:
        """Advance by ``duration`` seconds (not a tick) under one held command.

        For sections between ticks (``hopper_sim.run.stability`` finds the apex
        inside a tick this way).  The tick grid restarts at the new time: t0 =
        that time, no ticks since.  Returns the event count (:meth:`last_events`).
        """
        if not duration > 0.0:
            raise ValueError(f"advance: duration must be > 0, got {duration}")
        Z = self._Z
        Z[ig.Z_T0] = Z[ig.Z_T]
        Z[ig.Z_TICKS] = 0.0
        C = self._C.copy()
        C[ig.C_DT] = float(duration)
        n = ig.tick(Z, self._P, self._A, C, float(tau),
                    min(max(float(chi_cmd), self._A[0]), self._A[1]), 0.0, 0.0, self._ev_t,
                    self._ev_k)
        Z[ig.Z_T0] = Z[ig.Z_T]
        Z[ig.Z_TICKS] = 0.0
        self._check()
        return n

    def last_events(self, n: int) -> list[Event]:
        return [Event(float(self._ev_t[i]), ig.EVENT_NAMES[int(self._ev_k[i])])
                for i in range(n)]

    def step_record(self, tau: float, chi_cmd: float, rec: np.ndarray, i: int) -> int:
        """step_fast, then write the new sample into ``rec[i]``: one call on hot loops."""
        n = ig.tick_packed(self._W, tau, chi_cmd, rec, i)
        failed = n < 0                         # -(n + 1): the tick failed
        if failed:
            n = -n - 1
        if n:
            self._ev_k[:n] = self._W[ig.W_EVK:ig.W_EVK + n]
        if failed:
            self._check()                      # raises SimulationDiverged
        return n

    def step_row(self, tau: float, chi_cmd: float) -> np.ndarray:
        """step_fast, then the new sample (:meth:`record_row`'s view): one compiled call
        instead of two, for nodes that publish each sample."""
        self.step_record(tau, chi_cmd, self._row2d, 0)
        return self._row

    def record_into(self, rec: np.ndarray, i: int) -> None:
        ig.record_row(self._Z, self._P, rec[i])

    def record_row(self) -> np.ndarray:
        """The current sample as a RECORD_COLUMNS row (a view, copy to keep)."""
        ig.record_row(self._Z, self._P, self._row)
        return self._row

    def run_open_loop(self, taus: np.ndarray, chis: np.ndarray) -> np.ndarray:
        """Apply one (tau, chi) per tick; returns the (N, len(RECORD_COLUMNS)) samples."""
        taus = np.ascontiguousarray(taus, dtype=np.float64)
        chis = np.clip(np.ascontiguousarray(chis, dtype=np.float64), self._A[0], self._A[1])
        if taus.shape != chis.shape or taus.ndim != 1:
            raise ValueError("taus and chis must be 1-D arrays of equal length")
        if not (np.isfinite(taus).all() and np.isfinite(chis).all()):
            raise CommandError("non-finite values in the command sequence")
        rec = np.empty((taus.shape[0], ig.R_SIZE))
        done = ig.run_ticks(self._Z, self._P, self._A, self._C, taus, chis, rec)
        self._check()
        return rec[:done]

    def _check(self) -> None:
        status = int(self._Z[ig.Z_STATUS])
        if status != ig.ST_OK:
            # Z keeps the last good coordinates for non-finite *derived* values only;
            # report what we have, never continue from it.
            raise SimulationDiverged(ig.STATUS_NAMES[status], self.t, self.state)


@dataclass(frozen=True)
class EnergyParts:
    """Mechanical energy of the full planar model [J]."""

    kinetic: float
    gravitational: float
    elastic_leg: float
    elastic_ground: float

    @property
    def elastic(self) -> float:
        return self.elastic_leg + self.elastic_ground

    @property
    def total(self) -> float:
        return self.kinetic + self.gravitational + self.elastic


def energy_parts(state: State, model: ModelParams) -> EnergyParts:
    """All energy of ``state`` (full eq. 7: rotations and horizontal motion included)."""
    q = np.array([state.x0, state.y0, state.theta1, state.theta2, state.w])
    qd = np.array([state.dx0, state.dy0, state.dtheta1, state.dtheta2, state.dw])
    parts = dynamics.energy_parts(q, qd, state.chi, state.contact, state.x_td,
                                  dynamics.pack_model(model))
    return EnergyParts(*(float(v) for v in parts))
