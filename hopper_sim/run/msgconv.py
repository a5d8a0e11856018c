"""Conversions between the core's quantities and what the ROS messages carry.

Pure functions on floats (no ROS import).  The sim node uses :func:`measurements`
to fill its messages, the controller node uses :func:`sensed_from_measurements`
on what it receives, and the headless runner sends every sample through both,
so the controller sees bit-identical inputs headless and over DDS (lockstep
runs then reproduce headless runs exactly).  Frames: see ``conventions``.
"""
from __future__ import annotations

import math
from math import atan2 as _atan2  # hot loop: local names
from math import cos as _cos
from math import sin as _sin
from typing import NamedTuple

from hopper_control.sensing import Sensed


class Measurements(NamedTuple):
    """The numbers of /joint_states, /odom and /hopper/contact for one sample."""

    t: float
    hip: float          #: joint hip position theta1 - theta2 [rad]
    w: float            #: joint leg position [m]
    chi: float          #: joint leg_actuator position [m]
    dhip: float
    dw: float
    dchi: float
    x2: float           #: odom pose.position.x [m]
    z2: float           #: odom pose.position.z (paper y2) [m]
    qy: float           #: odom orientation y (pitch theta2 about +y)
    qw: float           #: odom orientation w
    vx: float           #: odom twist.linear.x, child frame base_link [m/s]
    vz: float           #: odom twist.linear.z, child frame
    wy: float           #: odom twist.angular.y = theta2' [rad/s]
    contact: int


def pitch_quaternion(pitch: float) -> tuple[float, float]:
    """(y, w) of the unit quaternion for a rotation ``pitch`` about +y (x = z = 0)."""
    return math.sin(0.5 * pitch), math.cos(0.5 * pitch)


def quaternion_pitch(qy: float, qw: float) -> float:
    """Pitch of a quaternion that rotates about y only."""
    return 2.0 * math.atan2(qy, qw)


def world_to_body(vx: float, vz: float, pitch: float) -> tuple[float, float]:
    """World (x, z) velocity -> base_link (x, z) components (Odometry twist frame)."""
    c, s = math.cos(pitch), math.sin(pitch)
    return c * vx - s * vz, s * vx + c * vz


def body_to_world(bx: float, bz: float, pitch: float) -> tuple[float, float]:
    c, s = math.cos(pitch), math.sin(pitch)
    return c * bx + s * bz, -s * bx + c * bz


def measurements(row) -> Measurements:
    """From a ``hopper_sim.physics.sim.RECORD_COLUMNS`` row (list or array)."""
    th2 = row[4]
    qy, qw = pitch_quaternion(th2)
    vx, vz = world_to_body(row[15], row[16], th2)
    return Measurements(row[0], row[3] - th2, row[5], row[11], row[8] - row[9], row[10],
                        row[12], row[13], row[14], qy, qw, vx, vz, row[9], int(row[21]))


def sensed_from_measurements(m: Measurements, out: Sensed | None = None) -> Sensed:
    """What the controller senses, rebuilt from message contents only."""
    s = out if out is not None else Sensed()
    th2 = quaternion_pitch(m.qy, m.qw)
    dx2, dy2 = body_to_world(m.vx, m.vz, th2)
    s.t = m.t
    s.theta2 = th2
    s.theta1 = th2 + m.hip
    s.dtheta2 = m.wy
    s.dtheta1 = m.wy + m.dhip
    s.w = m.w
    s.dw = m.dw
    s.chi = m.chi
    s.x2 = m.x2
    s.y2 = m.z2
    s.dx2 = dx2
    s.dy2 = dy2
    s.contact = m.contact != 0
    return s


def sensed_from_row(row, out: Sensed) -> Sensed:
    """``sensed_from_measurements(measurements(row), out)`` without the tuple.

    The same floating-point operations in the same order (a test checks the
    results are bit-identical), inlined for the headless runner's hot loop:
    pitch_quaternion, world_to_body, quaternion_pitch, body_to_world.
    """
    th2_true = row[4]
    h = 0.5 * th2_true
    qy, qw = _sin(h), _cos(h)
    c, s = _cos(th2_true), _sin(th2_true)
    vx_w, vz_w = row[15], row[16]
    vx, vz = c * vx_w - s * vz_w, s * vx_w + c * vz_w
    th2 = 2.0 * _atan2(qy, qw)
    c, s = _cos(th2), _sin(th2)
    wy = row[9]
    out.t = row[0]
    out.theta2 = th2
    out.theta1 = th2 + (row[3] - th2_true)
    out.dtheta2 = wy
    out.dtheta1 = wy + (row[8] - wy)
    out.w = row[5]
    out.dw = row[10]
    out.chi = row[11]
    out.x2 = row[13]
    out.y2 = row[14]
    out.dx2 = c * vx + s * vz
    out.dy2 = -s * vx + c * vz
    out.contact = row[21] != 0.0
    return out

