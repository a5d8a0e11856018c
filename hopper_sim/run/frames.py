"""/tf, /tf_static and the markers of the robot, from what /joint_states and /odom carry.

What robot_state_publisher does with the URDF, for the hopper's planar joints
(hopper_sim.model.urdf): each moving frame's pose in its parent from its joint's
position, the odom -> base_link pose from /odom.  The headless bag writer calls
this on column arrays, the recorder and the Foxglove server on one state at a
time: one set of formulas (numpy takes floats and arrays alike).  The joints come
from the model parameters (``urdf.joints``) or from a received /robot_description
(``urdf.joints_from_urdf``), so a recorder needs no parameters of its own.

Rate: the first state of each 1 / VIZ_RATE_HZ slot of sim time (conventions);
the CG print (Sec. IV: "the locus of points over which the center of gravity
will travel during ... stance", Fig. 9) is drawn from x2 at the last TOUCHDOWN
to x2 at the following LIFT-OFF (to x2 now, during stance), on the ground.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hopper_sim.model import conventions as cv
from hopper_sim.model import urdf
from hopper_sim.model.urdf import GeometryError, Joint
from hopper_sim.run import wire

#: joint name -> the /joint_states field (wire.JOINT_STATES) holding its position
POSITION_FIELD = {f.joint: f.name for f in wire.JOINT_STATES.fields
                  if f.joint is not None and f.path.startswith("position")}
#: the /odom fields (wire.ODOM) of the odom -> base_link pose, as (x, z, qy, qw)
ODOM_POSE = ("x2", "z2", "qy", "qw")
VIZ_PERIOD_NS = round(cv.NS / cv.VIZ_RATE_HZ)


class Frames:
    """The frames of one robot model: poses from joint positions, messages' values."""

    def __init__(self, joints: Sequence[Joint]) -> None:
        by_child = {j.child: j for j in joints}
        try:
            self.moving = [by_child[c] for _, c in wire.TF_MOVING[1:]]
            self.fixed = [by_child[c] for _, c in wire.TF_FIXED]
        except KeyError as exc:
            raise GeometryError(f"robot model: no joint to frame {exc}") from None
        for j, (parent, _) in zip(self.moving + self.fixed, wire.TF_MOVING[1:] + wire.TF_FIXED):
            if j.parent != parent:
                raise GeometryError(f"robot model: joint {j.name} hangs {j.child} on "
                                    f"{j.parent}, expected {parent}")
        names = {j.name for j in self.moving}
        if names != set(POSITION_FIELD) or any(j.kind != "fixed" for j in self.fixed):
            raise GeometryError(f"robot model: moving joints {sorted(names)}, expected the "
                                f"/joint_states joints {sorted(POSITION_FIELD)}")
        self.by_name = {j.name: j for j in joints}
        hip = self.by_name[cv.JOINT_HIP]
        self.body_height = urdf.body_height(-hip.origin[1])   # r2 = the hip's depth

    @classmethod
    def from_urdf(cls, text: str) -> Frames:
        return cls(urdf.joints_from_urdf(text))

    # -- poses ---------------------------------------------------------------------
    def local(self, js: Mapping[str, Any], odom: Mapping[str, Any]) -> list[tuple]:
        """Pose of each TF_MOVING child in its parent (x, z, qy, qw)."""
        base = tuple(odom[k] for k in ODOM_POSE)
        return [base] + [urdf.joint_pose(j, js[POSITION_FIELD[j.name]]) for j in self.moving]

    def world(self, js: Mapping[str, Any], odom: Mapping[str, Any]) -> dict[str, tuple]:
        """Pose of every frame in odom."""
        out = {cv.FRAME_ODOM: (0.0, 0.0, 0.0, 1.0)}
        for (parent, child), pose in zip(wire.TF_MOVING, self.local(js, odom)):
            out[child] = urdf.compose(out[parent], pose)
        for (parent, child), j in zip(wire.TF_FIXED, self.fixed):
            out[child] = urdf.compose(out[parent], urdf.joint_pose(j, 0.0))
        return out

    # -- message values (codec field name -> value or array) -----------------------------
    def tf(self, sec: Any, nsec: Any, js: Mapping[str, Any], odom: Mapping[str, Any]) -> dict:
        return _items(wire.TF, sec, nsec, self.local(js, odom))

    def tf_static(self, sec: Any, nsec: Any) -> dict:
        return _items(wire.TF_STATIC, sec, nsec, [urdf.joint_pose(j, 0.0) for j in self.fixed])

    def markers(self, sec: Any, nsec: Any, js: Mapping[str, Any], odom: Mapping[str, Any],
                contact: Any, cg_print: tuple[Any, Any]) -> dict:
        w = self.world(js, odom)
        (bx, bz, qy, qw), hip, foot = w[cv.FRAME_BASE], w[cv.FRAME_HIP], w[cv.FRAME_FOOT]
        stance = np.asarray(contact) != 0
        colour = {c: np.where(stance, urdf.COLOURS["stance"][i], urdf.COLOURS["foot"][i])
                  for i, c in enumerate("rgb")}
        values = {"body_x": bx, "body_z": bz, "body_qy": qy, "body_qw": qw,
                  "body_height": self.body_height + 0.0 * bx,
                  "leg_hip_x": hip[0], "leg_hip_z": hip[1], "leg_foot_x": foot[0],
                  "leg_foot_z": foot[1], "foot_x": foot[0], "foot_z": foot[1],
                  **{f"foot_{c}": v for c, v in colour.items()},
                  "cg_print_start": cg_print[0], "cg_print_end": cg_print[1], "ground_x": bx}
        for i in range(len(wire.MARKER_PARTS)):
            s, n = wire.stamp_names(i)
            values[s], values[n] = sec, nsec
        return values


def _items(codec: wire.Codec, sec: Any, nsec: Any, poses: Sequence[tuple]) -> dict:
    out: dict = {}
    for i, pose in enumerate(poses):
        s, n = wire.stamp_names(i)
        out[s], out[n] = sec, nsec
        out.update({f"{k}{i}": v for k, v in zip(wire.POSE_NAMES, pose)})
    return out


def pack(codec: wire.Codec, values: Mapping[str, Any]) -> bytes:
    """One message of ``codec`` from the values by name (floats)."""
    return codec.pack([values[n] for n in codec.names])


# ------------------------------------------------------------------- which states
def due_mask(ns: np.ndarray, last_slot: int | None) -> tuple[np.ndarray, int | None]:
    """Which of these stamps [ns] are drawn (the first of each VIZ_PERIOD_NS slot) and
    the slot of the last one; ``last_slot``: that of the states before them."""
    slot = np.asarray(ns, dtype=np.int64) // VIZ_PERIOD_NS
    prev = np.concatenate(([-1 if last_slot is None else last_slot], slot[:-1]))
    return slot != prev, (int(slot[-1]) if len(slot) else last_slot)


class Decimator:
    """:func:`due_mask` one stamp at a time."""

    def __init__(self) -> None:
        self.slot: int | None = None

    def due(self, ns: int) -> bool:
        slot = ns // VIZ_PERIOD_NS
        if slot == self.slot:
            return False
        self.slot = slot
        return True


class CgPrint:
    """The CG print (module doc), state carried from one call to the next."""

    def __init__(self) -> None:
        self.contact = False
        self.start: float | None = None   # x2 at the last touchdown
        self.end: float | None = None     # x2 at the last lift-off after it

    def update(self, x2: float, contact: bool) -> tuple[float, float]:
        if contact and not self.contact:
            self.start = x2
        elif not contact and self.contact:
            self.end = x2
        self.contact = contact
        if self.start is None:
            return x2, x2
        return self.start, x2 if contact or self.end is None else self.end

    def columns(self, x2: np.ndarray, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`update` over arrays (one chunk of a run)."""
        x2 = np.asarray(x2, dtype=np.float64)
        c = np.asarray(contact) != 0
        n = len(x2)
        if n == 0:
            return x2.copy(), x2.copy()
        prev = np.concatenate(([self.contact], c[:-1]))
        idx = np.arange(n)
        last_td = np.maximum.accumulate(np.where(c & ~prev, idx, -1))
        last_lo = np.maximum.accumulate(np.where(~c & prev, idx, -1))
        carried_start = np.nan if self.start is None else self.start
        carried_end = np.nan if self.end is None else self.end
        start = np.where(last_td >= 0, x2[np.maximum(last_td, 0)], carried_start)
        end = np.where(last_lo >= 0, x2[np.maximum(last_lo, 0)], carried_end)
        # a lift-off before this chunk's first touchdown ended the carried print, not this one
        end = np.where(c | np.isnan(start), x2, end)
        start = np.where(np.isnan(start), x2, start)
        end = np.where(np.isnan(end), x2, end)
        # state for the next chunk
        self.contact = bool(c[-1])
        if last_td[-1] >= 0:
            self.start = float(x2[last_td[-1]])
        if last_lo[-1] >= 0:
            self.end = float(x2[last_lo[-1]])
        return start, end


class StateJoiner:
    """Joins one state's /joint_states, /odom and /hopper/contact (by stamp, as the
    recorder logs them) and says which states are drawn: the recorder's and the
    Foxglove server's one rule (:func:`due_mask`, :class:`CgPrint`)."""

    PARTS = {cv.TOPIC_JOINT_STATES: "js", cv.TOPIC_ODOM: "odom", cv.TOPIC_CONTACT: "contact"}
    _JS, _ODOM = wire.JOINT_STATES.names, wire.ODOM.names
    #: states kept waiting for a missing part (a lost message must not grow the table)
    PENDING = 64

    def __init__(self) -> None:
        self.pending: dict[int, dict] = {}
        self.cg = CgPrint()
        self.due = Decimator()

    def offer(self, topic: str, data: bytes, ns: int) -> tuple | None:
        """(ns, js, odom, contact, cg print) when this message completes a drawn state.

        Cheap per message (the recorder takes 3 kHz of them): the bytes wait unread;
        /odom is read only where the CG print can change (contact switched) or the
        state is drawn, /joint_states only where it is drawn.  The print's rule sees
        every switch, so the result is :meth:`CgPrint.update` of every state.
        """
        state = self.pending.setdefault(ns, {})
        state[self.PARTS[topic]] = data
        if len(state) < len(self.PARTS):
            if len(self.pending) > self.PENDING:
                self.pending.pop(next(iter(self.pending)))
            return None
        del self.pending[ns]
        contact = wire.parse_contact(state["contact"])
        if contact is None:
            return None
        stance = contact != 0
        due = self.due.due(ns)
        if not due and stance == self.cg.contact:
            return None
        got = wire.parse_odom(state["odom"])
        if got is None:
            return None
        odom = dict(zip(self._ODOM, got[1]))
        cg = self.cg.update(odom["x2"], stance)
        if not due:
            return None
        got = wire.parse_joint_states(state["js"])
        if got is None:
            return None
        return ns, dict(zip(self._JS, got[1])), odom, contact, cg
