"""The robot model (URDF) of Fig. 1, generated from the model parameters; planar pose algebra.

Links and joints (names: conventions.py; frames follow its REP 103 mapping, the
paper's x is x, the paper's y is z, the paper's angles are pitch about +y; the
robot moves in the x-z plane and turns about y)::

    base_link  body: M2, I2 at its origin (the body CG, pitched theta2)
      hip (revolute, axis +y, at (0, 0, -r2): the hip is r2 below the body CG
           along the body), position theta1 - theta2
        hip_link  turns with the leg (pitch theta1); massless (the paper lumps
                  everything above the spring into the body)
          leg (prismatic, axis -z, at (0, 0, r1)), position w, the foot-to-hip
              distance: the foot is w from the hip down the leg
            leg_link  the leg below the spring: M1, I1 at its origin, the leg CG
              foot_joint (fixed, at (0, 0, -r1)): the leg CG is r1 from the foot
                foot  the foot point (x0, y0)
          leg_actuator (prismatic, axis -z), position chi
            actuator_link  the actuator's end, where the spring's top sits

So forward kinematics with the /joint_states positions and the /odom pose gives
hip = body CG - r2 (sin theta2, cos theta2) and foot = hip - w (sin theta1,
cos theta1): the positions of hopper_sim.model.kinematics (Fig. 1).

A planar pose is (x, z, qy, qw): a translation in x-z and a rotation about y as
the quaternion (0, qy, 0, qw).  The functions take floats or numpy arrays alike.
No third-party import: the XML is built as text, read back with the standard
library.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ParameterError, SimParams

ROBOT_NAME = "hopper"

# Drawing sizes [m] (choice: the paper gives masses and lengths, no shapes).  The body is
# a box around its CG reaching the hip (2 r2 tall, plus its width); the leg a rod of the
# spring's rest length k0 from the foot, so at rest it reaches the hip.
BODY_WIDTH = 0.15     #: x extent of the body box
BODY_DEPTH = 0.30     #: y extent (out of the plane)
LEG_RADIUS = 0.02
FOOT_RADIUS = 0.03
HIP_RADIUS = 0.04     #: the hinge, a cylinder along y
ACTUATOR_RADIUS = 0.035
ACTUATOR_THICKNESS = 0.02   #: the spring seat, a disc at the actuator's end
CG_PRINT_WIDTH = 0.03      #: line width of the CG print (marker)
GROUND_LENGTH = 4.0        #: ground slab under the robot (marker), x extent; it follows
GROUND_THICKNESS = 0.01    #: the body, the viewer's grid shows the travel
#: colours (r, g, b, a) of the parts, also used by the markers
COLOURS = {"body": (0.2, 0.4, 0.8, 1.0), "leg": (0.9, 0.5, 0.1, 1.0),
           "foot": (0.3, 0.3, 0.3, 1.0), "hinge": (0.5, 0.5, 0.5, 1.0),
           "actuator": (0.8, 0.1, 0.6, 1.0), "stance": (0.9, 0.1, 0.1, 1.0),
           "cg_print": (0.1, 0.8, 0.2, 1.0), "ground": (0.6, 0.6, 0.55, 1.0)}


class GeometryError(ParameterError):
    """The model's lengths describe no drawable robot."""


@dataclass(frozen=True)
class Joint:
    """One URDF joint: origin (x, z) in the parent (no rotation), axis, limits."""

    name: str
    kind: str                 #: revolute | prismatic | fixed
    parent: str
    child: str
    origin: tuple[float, float]              #: (x, z) [m] in the parent frame
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    velocity: float = 0.0


def check_drawable(sim: Any) -> None:
    """Refuse lengths no drawing can show (``sim``: SimParams or anything shaped like it)."""
    m = sim.model
    if not (m.k0 > 0.0 and 0.0 <= m.r1 <= m.k0):
        raise GeometryError(f"model.r1 = {m.r1} m with model.k0 = {m.k0} m cannot be drawn: "
                            "the leg CG must lie on the leg, 0 <= r1 <= k0")
    if not m.r2 >= 0.0:
        raise GeometryError(f"model.r2 = {m.r2} m cannot be drawn: the hip is r2 >= 0 "
                            "below the body CG")


def joints(sim: SimParams) -> tuple[Joint, ...]:
    """The joints of the model, parents first (module doc).

    Limits: positions as the model allows them (the stop engages at w = k0 + chi,
    eq. 45, so w <= k0 + chi_max at rest); hip effort tau_max; leg and actuator
    effort the spring's force at full compression, K_L (k0 + chi_max).  URDF needs a
    velocity for each: a joint faster than these would carry more kinetic energy than
    integrator.max_energy allows (|v| <= sqrt(2 E / m) per body); the actuator's is the
    peak of a time-optimal full stroke, sqrt(accel (chi_max - chi_min)).
    """
    check_drawable(sim)
    m, a, e = sim.model, sim.actuator, sim.integrator.max_energy

    def v(mass: float) -> float:
        return math.sqrt(2.0 * e / mass)
    spring = m.K_L * (m.k0 + a.chi_max)
    down = (0.0, 0.0, -1.0)
    return (
        Joint(cv.JOINT_HIP, "revolute", cv.FRAME_BASE, cv.FRAME_HIP, (0.0, -m.r2),
              (0.0, 1.0, 0.0), -math.pi, math.pi, a.tau_max, v(m.I1) + v(m.I2)),
        Joint(cv.JOINT_LEG, "prismatic", cv.FRAME_HIP, cv.FRAME_LEG, (0.0, m.r1), down,
              0.0, m.k0 + a.chi_max, spring, v(m.M1) + v(m.M2)),
        Joint(cv.JOINT_FOOT, "fixed", cv.FRAME_LEG, cv.FRAME_FOOT, (0.0, -m.r1)),
        Joint(cv.JOINT_LEG_ACTUATOR, "prismatic", cv.FRAME_HIP, cv.FRAME_ACTUATOR, (0.0, 0.0),
              down, a.chi_min, a.chi_max, spring, math.sqrt(a.accel * (a.chi_max - a.chi_min))),
    )


# ------------------------------------------------------------------ planar poses
def joint_pose(j: Joint, q: Any) -> tuple[Any, Any, Any, Any]:
    """Pose of ``j.child`` in ``j.parent`` at joint position ``q`` (float or array)."""
    ox, oz = j.origin
    if j.kind == "revolute":
        if j.axis != (0.0, 1.0, 0.0):
            raise ValueError(f"{j.name}: a planar revolute joint turns about +y")
        zero = 0.0 * q
        return ox + zero, oz + zero, np.sin(0.5 * q), np.cos(0.5 * q)
    if j.kind == "prismatic":
        if j.axis[1] != 0.0:
            raise ValueError(f"{j.name}: a planar prismatic joint moves in x-z")
        zero = 0.0 * q
        return ox + j.axis[0] * q, oz + j.axis[2] * q, zero, zero + 1.0
    return ox, oz, 0.0, 1.0


def compose(a: tuple, b: tuple) -> tuple:
    """Pose ``b`` (in frame A) expressed in A's parent, ``a`` being A's pose there."""
    ax, az, ay, aw = a
    bx, bz, by, bw = b
    c, s = aw * aw - ay * ay, 2.0 * ay * aw     # cos, sin of A's pitch
    return (ax + c * bx + s * bz, az - s * bx + c * bz, ay * bw + aw * by, aw * bw - ay * by)


# ------------------------------------------------------------------------- URDF
def _num(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_num(x) for x in xs)


def _inertial(mass: float, inertia: float) -> list[str]:
    # The planar model has only the moment about y; the out-of-plane moments are set
    # equal to it so the tensor is physical (triangle inequality) for tools that check.
    i = _num(inertia)
    return ["    <inertial>", '      <origin xyz="0 0 0" rpy="0 0 0"/>',
            f'      <mass value="{_num(mass)}"/>',
            f'      <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/>',
            "    </inertial>"]


def _visual(geometry: str, colour: str, xyz: tuple = (0.0, 0.0, 0.0),
            rpy: tuple = (0.0, 0.0, 0.0)) -> list[str]:
    return ["    <visual>", f'      <origin xyz="{_vec(*xyz)}" rpy="{_vec(*rpy)}"/>',
            f"      <geometry>{geometry}</geometry>", f'      <material name="{colour}"/>',
            "    </visual>"]


def _box(x: float, y: float, z: float) -> str:
    return f'<box size="{_vec(x, y, z)}"/>'


def _cylinder(radius: float, length: float) -> str:
    return f'<cylinder radius="{_num(radius)}" length="{_num(length)}"/>'


def _sphere(radius: float) -> str:
    return f'<sphere radius="{_num(radius)}"/>'


def body_height(r2: Any) -> Any:
    """z extent of the body box [m]: from the hip to as far above the CG, plus its width."""
    return 2.0 * r2 + BODY_WIDTH


def robot_urdf(sim: SimParams) -> str:
    """The URDF of the model (module doc) for these parameters; deterministic text."""
    js = joints(sim)
    m = sim.model
    out = ['<?xml version="1.0"?>',
           "<!-- Raibert & Brown (1984) planar one-legged hopper, Fig. 1; generated by",
           "     hopper_sim.model.urdf from the model parameters (hopper urdf). Planar:",
           "     x forward, z up, pitch about y (REP 103). -->",
           f"<robot name={quoteattr(ROBOT_NAME)}>"]
    for name in ("body", "hinge", "leg", "foot", "actuator"):   # the links' materials
        rgba = COLOURS[name]
        out.append(f'  <material name="{name}"><color rgba="{_vec(*rgba)}"/></material>')
    hip_rpy = (math.pi / 2, 0.0, 0.0)   # a cylinder's axis is z: turned onto y
    links = {
        cv.FRAME_BASE: _inertial(m.M2, m.I2) + _visual(
            _box(BODY_WIDTH, BODY_DEPTH, body_height(m.r2)), "body"),
        cv.FRAME_HIP: _visual(_cylinder(HIP_RADIUS, BODY_DEPTH), "hinge", rpy=hip_rpy),
        cv.FRAME_LEG: _inertial(m.M1, m.I1) + _visual(
            _cylinder(LEG_RADIUS, m.k0), "leg", xyz=(0.0, 0.0, 0.5 * m.k0 - m.r1)),
        cv.FRAME_FOOT: _visual(_sphere(FOOT_RADIUS), "foot"),
        cv.FRAME_ACTUATOR: _visual(_cylinder(ACTUATOR_RADIUS, ACTUATOR_THICKNESS), "actuator"),
    }
    for name, body in links.items():
        out += [f"  <link name={quoteattr(name)}>", *body, "  </link>"]
    for j in js:
        out += [f"  <joint name={quoteattr(j.name)} type={quoteattr(j.kind)}>",
                f"    <parent link={quoteattr(j.parent)}/>",
                f"    <child link={quoteattr(j.child)}/>",
                f'    <origin xyz="{_vec(j.origin[0], 0.0, j.origin[1])}" rpy="0 0 0"/>']
        if j.kind != "fixed":
            out += [f'    <axis xyz="{_vec(*j.axis)}"/>',
                    f'    <limit lower="{_num(j.lower)}" upper="{_num(j.upper)}" '
                    f'effort="{_num(j.effort)}" velocity="{_num(j.velocity)}"/>']
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"


def joints_from_urdf(text: str) -> tuple[Joint, ...]:
    """The planar joints of a URDF this module wrote (what /robot_description carries).

    Raises GeometryError for text that is not such a model (not XML, rotated origins,
    joints out of the x-z plane)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise GeometryError(f"robot_description is not XML: {exc}") from exc
    out = []
    for el in root.iter("joint"):
        try:
            origin = el.find("origin")
            xyz = [float(x) for x in (origin.get("xyz", "0 0 0") if origin is not None
                                      else "0 0 0").split()]
            rpy = [float(x) for x in (origin.get("rpy", "0 0 0") if origin is not None
                                      else "0 0 0").split()]
            axis_el = el.find("axis")
            axis = tuple(float(x) for x in (axis_el.get("xyz") if axis_el is not None
                                            else "0 0 0").split())
            lim = el.find("limit")
            limits = [float(lim.get(k, 0.0)) if lim is not None else 0.0
                      for k in ("lower", "upper", "effort", "velocity")]
            j = Joint(el.get("name"), el.get("type"), el.find("parent").get("link"),
                      el.find("child").get("link"), (xyz[0], xyz[2]), axis, *limits)
        except (AttributeError, ValueError, IndexError, TypeError) as exc:
            raise GeometryError(f"robot_description: joint {el.get('name')!r} unreadable "
                                f"({exc})") from exc
        if len(xyz) != 3 or xyz[1] != 0.0 or any(rpy) or len(axis) != 3:
            raise GeometryError(f"robot_description: joint {j.name!r} is not planar "
                                "(origin off the x-z plane or rotated)")
        out.append(j)
    return tuple(out)
