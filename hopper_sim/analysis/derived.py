"""Quantities that need the model parameters (not in the bag), and the paper's windows.

Energies reuse hopper_sim.model.energy: :func:`energy_series` evaluates
``physics.sim.energy_parts`` (eq. 7 in full, absolute heights) sample by sample;
:func:`vertical_energy_at` evaluates ``energy.vertical_energy`` (E_STANCE of
eq. 7, what the controller uses).  In vertical hopping (theta1 = theta2 = 0,
no horizontal motion) both are the paper's "vertical energy" of Fig. 4.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hopper_sim.model import energy
from hopper_sim.model import kinematics as kin
from hopper_sim.model.params import ModelParams
from hopper_sim.model.state import State
from hopper_sim.physics.sim import energy_parts
from hopper_sim.run.rundata import Run

FloatArray = npt.NDArray[np.float64]


def load_model(params: str | Path | None = None) -> ModelParams:
    """Model parameters: None -> config/hopper.yaml (else Appendix II defaults);
    a ROS 2 params file (its ``sim`` / ``/**`` model section only) or a scenario
    name or file (its model at t = 0)."""
    from hopper_sim.model.params import SimParams, default_config_dir, load_params_file
    from hopper_sim.run import scenario

    def from_params_file(p: Path) -> ModelParams:
        return SimParams.from_ros_params(load_params_file(p, "sim")).model

    if params is None:
        default = default_config_dir() / "hopper.yaml"
        return from_params_file(default) if default.exists() else ModelParams()
    p = Path(params)
    if p.exists() and p.suffix in (".yaml", ".yml"):
        import yaml

        doc = yaml.safe_load(p.read_text()) or {}
        if isinstance(doc, dict) and "scenario" not in doc:
            return from_params_file(p)
    return scenario.load(params).sim.model


def _stance_anchor(run: Run) -> FloatArray:
    """x_td: foot x at the start of the current stance (ground spring rest point)."""
    td = run.events.touchdown
    anchor = np.full(run.n, run.x0[0] if run.n else 0.0)
    if td.size:
        j = np.searchsorted(td, np.arange(run.n), "right") - 1
        anchor = np.where(j >= 0, run.x0[td[np.clip(j, 0, None)]], anchor)
    return anchor


@dataclass
class EnergySeries:
    t: FloatArray
    kinetic: FloatArray
    gravitational: FloatArray
    elastic: FloatArray       #: leg spring (or stop) + ground
    total: FloatArray


def energy_series(run: Run, model: ModelParams, sl: slice | None = None,
                  vertical: bool = True) -> EnergySeries:
    """Energy parts [J] of every sample in ``sl``, from hopper_sim.physics.sim.energy_parts.

    ``vertical`` (Fig. 4): the kinetic part is that of the vertical motion only,
    (M1 y1'^2 + M2 y2'^2) / 2, and the ground spring counts its vertical
    deflection only, as in eq. (7); gravitational and leg-spring (or stop) parts
    are energy_parts' own.  ``vertical=False``: energy_parts unchanged (rotation
    and horizontal motion included).  In vertical hopping the two agree.
    """
    sl = sl or slice(0, run.n)
    idx = range(*sl.indices(run.n))
    dx0, dy0 = run.foot_velocity(model, sl)
    anchor = _stance_anchor(run)[sl]
    parts = np.empty((len(idx), 4))
    for k, i in enumerate(idx):
        st = State(x0=float(run.x0[i]), y0=float(run.y0[i]), theta1=float(run.theta1[i]),
                   theta2=float(run.theta2[i]), w=float(run.w[i]), dx0=float(dx0[k]),
                   dy0=float(dy0[k]), dtheta1=float(run.dtheta1[i]),
                   dtheta2=float(run.dtheta2[i]), dw=float(run.dw[i]), chi=float(run.chi[i]),
                   dchi=float(run.dchi[i]), x_td=float(anchor[k]),
                   contact=bool(run.contact[i]), t=float(run.t[i]))
        p = energy_parts(st, model)
        parts[k] = (p.kinetic, p.gravitational, p.elastic_leg, p.elastic_ground)
    if vertical:
        _, dy1 = kin.leg_cg_velocity(dx0, dy0, run.theta1[sl], run.dtheta1[sl], model)
        parts[:, 0] = 0.5 * (model.M1 * dy1 ** 2 + model.M2 * run.dy2[sl] ** 2)
        parts[:, 3] = np.where(run.contact[sl] == 1, 0.5 * model.K_G * run.y0[sl] ** 2, 0.0)
    el = parts[:, 2] + parts[:, 3]
    return EnergySeries(run.t[sl], parts[:, 0], parts[:, 1], el, parts.sum(axis=1))


def vertical_energy_at(run: Run, idx: npt.ArrayLike, model: ModelParams) -> FloatArray:
    """E_STANCE (eq. 7, hopper_sim.model.energy.vertical_energy) at sample indices [J].

    Indices outside the run give NaN.
    """
    idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
    out = np.full(idx.shape, np.nan)
    ok = (idx >= 0) & (idx < run.n)
    good = idx[ok]
    _, y1 = kin.leg_cg(run.x0[good], run.y0[good], run.theta1[good], model)
    _, dy1 = run.leg_cg_velocity(model, good)
    vals = [energy.vertical_energy(float(y1[k]), float(dy1[k]), float(run.y2[i]),
                                   float(run.dy2[i]), float(run.w[i]), float(run.chi[i]),
                                   float(run.y0[i]), model) for k, i in enumerate(good)]
    out[ok] = vals
    return out


# ---------------------------------------------------------------- paper windows
def phase_window(run: Run, seconds: float = 2.0) -> slice:
    """Fig. 3: the last ``seconds`` of the run."""
    return run.window(run.t[-1] - seconds, None)


def energy_window(run: Run, hops: int = 2) -> slice:
    """Fig. 4: ``hops`` complete strides from TOP to TOP, the last ones of the run.

    Falls back to the last 1.8 s (the paper's 7.5 .. 9.3 s) when there are too
    few TOP events.
    """
    top = run.events.top
    if top.size > hops:
        return slice(int(top[-hops - 1]), int(top[-1]) + 1)
    return run.window(run.t[-1] - 1.8, None)
