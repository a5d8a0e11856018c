"""``controller`` node: hosts hopper_control.HopperController, unchanged.

Inputs: /joint_states, /odom and /hopper/contact; once all three of one state
are in (same stamp; contact, which has no stamp, pairs with the /joint_states
it follows), the controller gets them through
``msgconv.sensed_from_measurements`` -- the conversion the headless runner
uses -- and /hopper/command (stamped with that state's stamp) and
/hopper/controller_phase (UInt8) go out within the same callback.

Setpoints: /cmd_vel (geometry_msgs/TwistStamped, linear.x [m/s]; plain Twist
with ``cmd_vel_stamped:=false``), /hopper/desired_height (std_msgs/Float64 [m]),
/hopper/desired_position (geometry_msgs/PointStamped, point.x [m]).  A stamped
setpoint whose stamp lies ahead of the state is held and applied at the first
state with t >= stamp - dt/2, before that state's update (the headless
runner's schedule rule); stamp 0, or one in the past, applies now.  Applied
setpoints show in the parameters control.speed, control.height, control.position.

Parameters: control.* (method and all gains), model.*, actuator.* -- all
settable while running (``ros2 param set /controller control.method 1``); a bad
value is refused with the reason.  ``scenario``: its ``set:`` overrides apply on
top; ``wait_for_subscribers``: hold the first answer until /hopper/command has
this many matched subscriptions (/hopper/controller_phase one fewer);
``rt_priority`` > 0: answer from a SCHED_FIFO thread (as the sim's).
Service ~/reset (std_srvs/Trigger): a fresh controller with the current parameters.
"""
from __future__ import annotations

from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from hopper_control.controller import HopperController
from hopper_control.params import ControllerParams
from hopper_control.sensing import Sensed
from hopper_sim import conventions as cv
from hopper_sim.msgconv import Measurements, sensed_from_measurements
from hopper_sim.params import ActuatorParams, ModelParams, ParameterError
from hopper_sim.scenario import split_overrides

from . import common as c

NODE_PARAMS = {"scenario": "", "cmd_vel_stamped": True, "wait_for_subscribers": 1,
               "rt_priority": 0}
GROUPS = {"control": ControllerParams, "model": ModelParams, "actuator": ActuatorParams}


class ControllerNode(c.HopperNode):
    def __init__(self):
        super().__init__("controller")
        defaults = c.group_defaults(ControllerParams(), ModelParams(), ActuatorParams())
        v = c.declare(self, {**defaults, **NODE_PARAMS}, c.group_docs(*GROUPS.values()),
                      read_only=("scenario", "cmd_vel_stamped"))
        if v["scenario"]:
            sim_o, ctl_o = split_overrides(c.scenario_overrides(v["scenario"]))
            over = {k: x for k, x in sim_o.items() if k.split(".")[0] in GROUPS}
            over.update({f"control.{k}": x for k, x in ctl_o.items()})
            v.update(over)
            self.set_parameters([Parameter(k, value=x) for k, x in over.items()])
        g = {name: cls.from_mapping({k.split(".", 1)[1]: v[k] for k in defaults
                                     if k.startswith(name + ".")}) for name, cls in GROUPS.items()}
        self.ctl = HopperController(g["control"], g["model"], g["actuator"])
        for contact in (False, True):  # load the compiled helpers now, not on the first state
            try:
                HopperController(g["control"], g["model"], g["actuator"]).update(
                    Sensed(w=g["model"].k0, chi=g["actuator"].chi_min, contact=contact))
            except Exception:  # noqa: BLE001 - a warm-up only
                pass
        self.wait_n = int(v["wait_for_subscribers"])
        c.set_rt_priority(self, int(v["rt_priority"]))
        self.add_on_set_parameters_callback(self._on_params)
        L = c.layouts()
        self.L_js, self.L_od, self.L_u8 = (L[cv.TOPIC_JOINT_STATES], L[cv.TOPIC_ODOM],
                                           L[cv.TOPIC_CONTACT])
        self.L_cmd = L[cv.TOPIC_COMMAND]
        for topic, cb in ((cv.TOPIC_JOINT_STATES, self._on_js), (cv.TOPIC_ODOM, self._on_odom),
                          (cv.TOPIC_CONTACT, self._on_contact)):
            self.create_subscription(L[topic].msg_type, topic, cb, c.CONTROL_IN_QOS, raw=True)
        self.cmd_pub = self.create_publisher(self.L_cmd.msg_type, cv.TOPIC_COMMAND, c.COMMAND_QOS)
        self.phase_pub = self.create_publisher(self.L_u8.msg_type, cv.TOPIC_CONTROLLER_PHASE,
                                               c.COMMAND_QOS)
        stamped = bool(v["cmd_vel_stamped"])
        self.create_subscription(
            TwistStamped if stamped else Twist, cv.TOPIC_CMD_VEL,
            lambda m: self._setpoint("speed", m.twist.linear.x, c.stamp_ns(m.header.stamp))
            if stamped else self._setpoint("speed", m.linear.x, 0), c.SETPOINT_QOS)
        self.create_subscription(Float64, cv.TOPIC_DESIRED_HEIGHT,
                                 lambda m: self._setpoint("height", m.data, 0), c.SETPOINT_QOS)
        self.create_subscription(
            PointStamped, cv.TOPIC_DESIRED_POSITION,
            lambda m: self._setpoint("position", m.point.x, c.stamp_ns(m.header.stamp)),
            c.SETPOINT_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.js, self.od, self.ct, self.last_js, self.early = {}, {}, {}, -1, None
        self.held: list[tuple[int, str, float]] = []
        self.sensed = Sensed()
        self.last_ns, self.dt_ns = -1, 1_000_000
        self.ready, self.stash = False, []
        self.counts = {"answered": 0, "dropped": 0}
        self.gate = self.create_timer(0.002, self._gate,
                                      clock=Clock(clock_type=ClockType.STEADY_TIME))

    # --- parameters ------------------------------------------------------------
    def _on_params(self, params):
        ch = {name: {} for name in GROUPS}
        for p in params:
            group, _, key = p.name.partition(".")
            if group in ch:
                ch[group][key] = p.value
        try:
            new_p = self.ctl.p.replace(**ch["control"])
            model = ModelParams.from_mapping({**self.ctl.m.as_dict(), **ch["model"]})
            act = ActuatorParams.from_mapping({**self.ctl.a.as_dict(), **ch["actuator"]})
        except (ParameterError, TypeError) as exc:
            return c.result(False, str(exc))
        if ch["control"]:
            self.ctl.set(**ch["control"])
            assert self.ctl.p == new_p
        if ch["model"] or ch["actuator"]:
            self.ctl.set_model(model, act)
        return c.result()

    def _setpoint(self, kind: str, value: float, stamp: int) -> None:
        if stamp == 0 or stamp <= self.last_ns:
            self._apply(kind, value)
        else:
            self.held.append((stamp, kind, value))
            self.held.sort(key=lambda h: h[0])

    def _apply(self, kind: str, value: float) -> None:
        res = self.set_parameters([Parameter(f"control.{kind}", value=float(value))])[0]
        if not res.successful:
            self.get_logger().warning(f"setpoint {kind} = {value} refused: {res.reason}")

    def _on_reset(self, _req, resp):
        self.ctl = HopperController(self.ctl.p, self.ctl.m, self.ctl.a)
        resp.success, resp.message = True, "controller reset"
        return resp

    # --- samples ---------------------------------------------------------------
    def _on_js(self, data: bytes) -> None:
        v = self.L_js.parse(data)
        if v is not None:
            ns = v[0] * c.NS + v[1]
            self.js[ns] = v
            if ns > self.last_js:
                self.last_js = ns
                if self.early is not None:
                    self.ct[ns], self.early = self.early, None
            self._try(ns)

    def _on_odom(self, data: bytes) -> None:
        v = self.L_od.parse(data)
        if v is not None:
            ns = v[0] * c.NS + v[1]
            self.od[ns] = v
            self._try(ns)

    def _on_contact(self, data: bytes) -> None:
        """Contact has no stamp: it belongs to the newest /joint_states without one.

        The sim publishes /joint_states, /odom, /hopper/contact of a state back to
        back, and a node's messages reach a subscriber in publishing order (one
        shared-memory/UDP port); a contact that comes first waits for its state.
        """
        v = self.L_u8.parse(data)
        if v is None:
            return
        ns = self.last_js
        if ns > self.last_ns and ns not in self.ct:
            self.ct[ns] = v[0]
            self._try(ns)
        else:
            self.early = v[0]

    def _try(self, ns: int) -> None:
        if ns not in self.ct or ns not in self.js or ns not in self.od:
            return
        sample = (ns, self.js.pop(ns), self.od.pop(ns), self.ct.pop(ns))
        for d in (self.js, self.od, self.ct):  # older incomplete states will never be
            for old in [k for k in d if k < ns]:
                del d[old]
                self.counts["dropped"] += d is self.js
        if self.ready:
            self._answer(*sample)
        else:
            self.stash.append(sample)

    def _gate(self) -> None:
        if not self.ready and self.cmd_pub.get_subscription_count() >= self.wait_n and \
                self.phase_pub.get_subscription_count() >= self.wait_n - 1:
            self.ready = True
            self.gate.cancel()
            for sample in self.stash:
                self._answer(*sample)
            self.stash.clear()

    def _answer(self, ns: int, j: tuple, o: tuple, contact: int) -> None:
        if ns <= self.last_ns:
            return
        if self.last_ns > 0:
            self.dt_ns = ns - self.last_ns
        self.last_ns = ns
        while self.held and 2 * ns >= 2 * self.held[0][0] - self.dt_ns:
            _, kind, value = self.held.pop(0)
            self._apply(kind, value)
        m = Measurements(ns / 1e9, j[2], j[3], j[4], j[5], j[6], j[7], o[2], o[3], o[4], o[5],
                         o[6], o[7], o[8], contact)
        tau, chi = self.ctl.update(sensed_from_measurements(m, self.sensed))
        self.cmd_pub.publish(self.L_cmd.pack((j[0], j[1], chi, tau)))
        self.phase_pub.publish(self.L_u8.pack((self.ctl.phase,)))
        self.counts["answered"] += 1

    def drain(self, executor) -> None:
        """Before exiting: the recorder has every command (repairs included)."""
        from rclpy.duration import Duration
        for pub in (self.cmd_pub, self.phase_pub):
            pub.wait_for_all_acked(Duration(seconds=2.0))

    def close(self) -> None:
        self.get_logger().info(f"answered {self.counts['answered']} states, "
                               f"dropped {self.counts['dropped']}")


def main(argv: list[str] | None = None) -> int:
    return c.run(ControllerNode, argv, __doc__)


if __name__ == "__main__":
    import sys
    sys.exit(main())
