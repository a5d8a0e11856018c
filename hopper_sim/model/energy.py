"""Energy bookkeeping (paper eqs. 7-14), shared by controller, tests and analysis.

Heights are absolute (y = 0 at the ground surface).  The paper instead takes the
potential energies as zero "when the hopper is standing vertically with the leg
spring at rest length and the foot just touching"; eq. (13)'s plain factor
M2/(M1+M2) is only right in that reference, so :func:`flight_energy` subtracts
the lift-off configuration's potential explicitly and both conventions agree.
"""
from __future__ import annotations

import math

from hopper_sim.model.params import ModelParams


def vertical_energy(y1: float, dy1: float, y2: float, dy2: float, w: float, chi: float,
                    y0: float, model: ModelParams) -> float:
    """E_STANCE of eq. (7): vertical energy with absolute heights [J].

    The ground term counts only with the foot in the ground (K_G = 0 for y0 > 0).
    The leg term is the spring alone: (7) is used in stance, where the stop is open.
    """
    m = model
    return vertical_energy_of(y1, dy1, y2, dy2, w, chi, y0, m.M1, m.M2, m.g, m.k0, m.K_L, m.K_G)


def vertical_energy_of(y1, dy1, y2, dy2, w, chi, y0, M1, M2, g, k0, K_L, K_G):
    """:func:`vertical_energy` with the model as numbers (also compiled by the
    controller kernel, ``hopper_control.kernel``: one formula for both)."""
    s = max(k0 - w + chi, 0.0)
    e = (M1 * g * y1 + M2 * g * y2 + 0.5 * M1 * dy1 * dy1 + 0.5 * M2 * dy2 * dy2
         + 0.5 * K_L * s * s)
    if y0 < 0.0:
        e += 0.5 * K_G * y0 * y0
    return e


def liftoff_potential(chi: float, model: ModelParams) -> float:
    """Gravitational potential at lift-off: upright, foot at y = 0, w = k0 + chi [J]."""
    m = model
    return liftoff_potential_of(chi, m.M1, m.M2, m.g, m.r1, m.r2, m.k0)


def liftoff_potential_of(chi, M1, M2, g, r1, r2, k0):
    """:func:`liftoff_potential` with the model as numbers."""
    return g * (M1 * r1 + M2 * (k0 + chi + r2))


def flight_energy(e_stance: float, chi: float, model: ModelParams) -> float:
    """Eq. (13): the energy left for flight after the lift-off loss (10) [J].

    Only the kinetic part at lift-off, ``e_stance - liftoff_potential``, is shared
    with the leg mass (eq. 9); the fraction M1/(M1+M2) of it is lost.
    """
    m = model
    pe_lo = liftoff_potential(chi, model)
    return pe_lo + m.M2 / (m.M1 + m.M2) * (e_stance - pe_lo)


def hop_energy(height: float, chi_flight: float, model: ModelParams) -> float:
    """Eq. (14): flight energy of a hop whose foot peaks ``height`` above the ground [J].

    The paper writes k0 for the flight leg length; with the actuator at
    ``chi_flight`` it is k0 + chi_flight.
    """
    m = model
    return hop_energy_of(height, chi_flight, m.M1, m.M2, m.g, m.r1, m.r2, m.k0)


def hop_energy_of(height, chi_flight, M1, M2, g, r1, r2, k0):
    """:func:`hop_energy` with the model as numbers."""
    return g * (M1 * (height + r1) + M2 * (height + k0 + chi_flight + r2))


def touchdown_loss(dy1: float, model: ModelParams) -> float:
    """Eq. (8): kinetic energy of the leg, dissipated when the foot stops [J]."""
    return 0.5 * model.M1 * dy1 * dy1


def liftoff_loss(dy2: float, model: ModelParams) -> float:
    """Eq. (10): loss in accelerating the leg to the body's speed at lift-off [J]."""
    m = model
    return m.M1 * m.M2 / (2.0 * (m.M1 + m.M2)) * dy2 * dy2


def actuator_extension(delta_e: float, chi: float, w: float, model: ModelParams) -> float:
    """Eq. (15): the change of chi that adds ``delta_e`` to the leg spring [m].

    Clamped to the physically possible: removing more energy than the spring
    holds returns the extension that empties it.
    """
    return actuator_extension_of(delta_e, chi, w, model.k0, model.K_L)


def actuator_extension_of(delta_e, chi, w, k0, K_L):
    """:func:`actuator_extension` with the model as numbers."""
    s = k0 - w + chi
    disc = s * s + 2.0 * delta_e / K_L
    return -s + math.sqrt(max(disc, 0.0))


def max_compression(height: float, model: ModelParams) -> float:
    """Eq. (16): peak leg shortening in stance for a hop of ``height`` [m]."""
    m = model
    a = m.M2 * m.g / m.K_L
    return a + math.sqrt(a * a + 2.0 * (m.M1 + m.M2) ** 2 * m.g * height / (m.M2 * m.K_L))


def stance_time(model: ModelParams) -> float:
    """Eq. (4): T_st = pi sqrt(M2 / K_L) [s]."""
    return math.pi * math.sqrt(model.M2 / model.K_L)
