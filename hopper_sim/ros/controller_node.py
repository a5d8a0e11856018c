"""``controller`` node: hosts hopper_control.HopperController, unchanged.

Inputs: /joint_states, /odom and /hopper/contact; once all three of one state
are in (``assembler.StateAssembler``), the controller gets them through the
conversion the headless runner uses (``wire.sensed_from_messages``), and /hopper/command (stamped with that
state's stamp) and /hopper/controller_phase (UInt8) go out within the same
callback.  Its time is the stamp of the state it answers (its /diagnostics
carry the last one), so it needs no /clock; ``use_sim_time:=true`` works too.
Once its readers have matched the writers of those three, it says so on ~/ready
(std_msgs/Empty, latched, once): a lockstep sim given its name holds its first state
until then.

Setpoints: /cmd_vel (geometry_msgs/TwistStamped, linear.x [m/s]; plain Twist
with ``cmd_vel_stamped:=false``), /hopper/desired_height (std_msgs/Float64 [m]),
/hopper/desired_position (geometry_msgs/PointStamped, point.x [m]): validated,
clamped and held until due by ``setpoints.SetpointGate`` (the headless runner's
schedule rule); applied setpoints show in control.speed, control.height,
control.position.

Parameters: control.*, model.*, actuator.*, limits.*, safety.* -- all settable
while running (``ros2 param set /controller control.method 1``), a bad value
refused with the reason -- and the node's own (``node_params.ControllerNodeParams``:
scenario, cmd_vel_stamped, wait_for_subscribers, rt_priority, lockstep).
Services: ~/reset (a fresh controller), ~/reset_estop (std_srvs/Trigger).

Safety (hopper_control.safety; every input counted on /diagnostics, faults
logged once per burst): every subscription is raw and parsed here, so bytes
that do not parse are counted, never raised; a state that cannot be read or
holds a non-finite value gets the passive safe output (tau = 0, chi =
chi_min); /hopper/estop True latches the e-stop (False does not release it):
until ~/reset_estop every answer is ``safety.EStop.output``: ``safety.safe_command``,
passive once the hopper has fallen (phase SAFE); the
state watchdog (off with ``lockstep:=true``, where the sim waits for us) sends
the passive safe output when no state came for ``safety.state_timeout``,
repeated every ``safety.safe_repeat``, and a state older than the last one
after such a gap means a restarted sim: a fresh controller takes over.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, Empty, Float64
from std_srvs.srv import Trigger

from hopper_control.controller import HopperController
from hopper_control.params import ControllerParams
from hopper_control.safety import (
    OK,
    EStop,
    FaultLog,
    SafetyParams,
    SetpointLimits,
    Watchdog,
    validate_setpoint,
)
from hopper_control.sensing import Sensed
from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ActuatorParams, ModelParams, ParameterError
from hopper_sim.ros import declare, diagnostics, qos, spin
from hopper_sim.ros.assembler import Sample, StateAssembler
from hopper_sim.ros.codec import decode, msg_class
from hopper_sim.ros.node_params import NODE_READ_ONLY, ControllerNodeParams, node_names
from hopper_sim.ros.setpoints import SetpointGate
from hopper_sim.run import wire
from hopper_sim.run.metrics import find_fall
from hopper_sim.run.scenario import split_overrides

SAFE = int(cv.ControllerPhase.SAFE)
#: a state this far after the last one answered is not the sim's next state [ns]
MAX_STAMP_JUMP_NS = 10 * cv.NS
#: this many complete states in a row older than the last answered: the sim's time
RESYNC_STATES = 50
GROUPS = {"control": ControllerParams, "model": ModelParams, "actuator": ActuatorParams,
          "limits": SetpointLimits, "safety": SafetyParams}


READ_ONLY = NODE_READ_ONLY["controller"]


class ControllerNode(spin.HopperNode):
    due_drain = 3   # the state watchdog: what has arrived first (a few events)

    def __init__(self):
        super().__init__("controller")
        self.np = declare.declare_group(self, ControllerNodeParams, read_only=READ_ONLY)
        defaults = declare.group_defaults(*(cls() for cls in GROUPS.values()))
        v = declare.declare(self, declare.group_specs(*(cls() for cls in GROUPS.values())))
        if self.np.scenario:
            sim_o, ctl_o = split_overrides(declare.scenario_overrides(self.np.scenario))
            over = {k: x for k, x in sim_o.items() if k.split(".")[0] in GROUPS}
            over.update({f"control.{k}": x for k, x in ctl_o.items()})
            v.update(over)
            self.set_parameters([Parameter(k, value=x) for k, x in over.items()])
        g = {name: cls.from_mapping({k.split(".", 1)[1]: v[k] for k in defaults
                                     if k.startswith(name + ".")}) for name, cls in GROUPS.items()}
        self.ctl = HopperController(g["control"], g["model"], g["actuator"])
        self.safety = g["safety"]
        self.gate = SetpointGate(g["limits"])
        self.faults = diagnostics.Faults(self, self.safety.log_quiet)
        self.gaps = FaultLog(quiet=self.safety.log_quiet)  # watchdog trips: logged per burst
        self.estop, self.estop_at = EStop(), -1
        # the state watchdog (wall clock); off in lockstep, where the sim waits for us
        self.states_wd = Watchdog(0.0 if self.np.lockstep else self.safety.state_timeout)
        self.next_safe, self.restarts = 0.0, 0
        self._warm_up(g)
        spin.set_rt_priority(self, self.np.rt_priority)
        self.add_on_set_parameters_callback(self._on_params)
        #: latched, once our readers have matched the writers of the sim's states: a
        #: lockstep sim given our name holds its first state until then
        self.listening = spin.ReadersMatched(self, [
            (self.subscribe(msg_class(codec.msgtype), codec.topic, cb, qos.CONTROL_IN_QOS),
             codec.msgtype, True)
            for codec, cb in ((wire.JOINT_STATES, self._on_js), (wire.ODOM, self._on_odom),
                              (wire.CONTACT, self._on_contact))])
        self.ready_pub = self.create_publisher(Empty, cv.PRIVATE_READY, qos.LATCHED_QOS)
        self.cmd_pub = self.create_publisher(msg_class(wire.COMMAND.msgtype), cv.TOPIC_COMMAND,
                                             qos.COMMAND_QOS)
        self.phase_pub = self.create_publisher(msg_class(wire.CONTROLLER_PHASE.msgtype),
                                               cv.TOPIC_CONTROLLER_PHASE, qos.COMMAND_QOS)
        stamped = self.np.cmd_vel_stamped
        self.subscribe(TwistStamped if stamped else Twist, cv.TOPIC_CMD_VEL,
                       self._on_cmd_vel_stamped if stamped else self._on_cmd_vel,
                       qos.SETPOINT_QOS)
        self.subscribe(Float64, cv.TOPIC_DESIRED_HEIGHT, self._on_height, qos.SETPOINT_QOS)
        self.subscribe(PointStamped, cv.TOPIC_DESIRED_POSITION, self._on_position,
                       qos.SETPOINT_QOS)
        self.subscribe(Bool, cv.TOPIC_ESTOP, self._on_estop, qos.ESTOP_QOS)
        self.serve(Trigger, cv.SRV_RESET, self._on_reset)
        self.serve(Trigger, cv.SRV_RESET_ESTOP, self._on_reset_estop)
        self.states = StateAssembler()
        self.sensed = Sensed()
        self.last_ns, self.dt_ns = -1, 1_000_000
        self.behind = 0   # complete states in a row older than the last answered
        self.ready, self.stash = False, []
        self.answered = 0
        self.fall = None   # metrics.Fall of the latched fall, logged once (reset: cleared)
        self.fall_text = ""
        self.gate_timer = self.create_timer(0.002, self._gate,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        # stamped with the sim time of the last state, as the sim stamps its own
        self.diag = diagnostics.Diagnostics(self, self.safety.diag_period,
                                            self._diag_values, self._status,
                                            lambda: max(self.last_ns, 0))

    @staticmethod
    def _warm_up(g) -> None:
        """Load the compiled helpers now, not on the first state."""
        for contact in (False, True):
            try:
                HopperController(g["control"], g["model"], g["actuator"]).update(
                    Sensed(w=g["model"].k0, chi=g["actuator"].chi_min, contact=contact))
            except Exception:  # a warm-up only: the first real state will tell
                pass

    # --- parameters ------------------------------------------------------------
    def _on_params(self, params):
        frozen = self.refuse_frozen(params)
        if not frozen.successful:
            return frozen
        ch = {name: {} for name in GROUPS}
        for p in params:
            group, _, key = p.name.partition(".")
            if group in ch:
                ch[group][key] = p.value
        try:
            node_p = self.np.replace(**declare.changes(ControllerNodeParams, params))
            for kind in ("speed", "height", "position"):
                if kind in ch["control"]:
                    verdict = validate_setpoint(kind, ch["control"][kind], self.gate.limits)
                    if verdict.action != OK:
                        raise ParameterError(f"control.{kind}: {verdict.reason} (limits.*)")
            new_p = self.ctl.p.replace(**ch["control"])
            model = ModelParams.from_mapping({**self.ctl.m.as_dict(), **ch["model"]})
            act = ActuatorParams.from_mapping({**self.ctl.a.as_dict(), **ch["actuator"]})
            limits = self.gate.limits.replace(**ch["limits"])
            safety = self.safety.replace(**ch["safety"])
        except (ParameterError, TypeError, ValueError) as exc:
            self.faults("parameter refused", str(exc))
            return declare.result(False, str(exc))
        self.np, self.gate.limits, self.safety = node_p, limits, safety
        diagnostics.apply_safety(self, safety)
        if not self.np.lockstep:
            self.states_wd.timeout = safety.state_timeout
        if ch["control"]:
            self.ctl.set(**ch["control"])
            assert self.ctl.p == new_p
        if ch["model"] or ch["actuator"]:
            self.ctl.set_model(model, act)
        return declare.result()

    # --- setpoints and services -------------------------------------------------
    def _on_cmd_vel_stamped(self, data: bytes) -> None:
        m = decode(data, "geometry_msgs/msg/TwistStamped")
        if m is None:
            return self.faults("speed setpoint unreadable", "/cmd_vel is not a TwistStamped")
        self._setpoint("speed", m.twist.linear.x, cv.stamp_ns(m.header.stamp), m.header.frame_id)

    def _on_cmd_vel(self, data: bytes) -> None:
        m = decode(data, "geometry_msgs/msg/Twist")
        if m is None:
            return self.faults("speed setpoint unreadable", "/cmd_vel is not a Twist")
        self._setpoint("speed", m.linear.x, 0)

    def _on_height(self, data: bytes) -> None:
        m = decode(data, "std_msgs/msg/Float64")
        if m is None:
            return self.faults("height setpoint unreadable", "not a Float64")
        self._setpoint("height", m.data, 0)

    def _on_position(self, data: bytes) -> None:
        m = decode(data, "geometry_msgs/msg/PointStamped")
        if m is None:
            return self.faults("position setpoint unreadable", "not a PointStamped")
        self._setpoint("position", m.point.x, cv.stamp_ns(m.header.stamp), m.header.frame_id)

    def _setpoint(self, kind: str, value: float, stamp: int, frame: str | None = None) -> None:
        out = self.gate.offer(kind, value, stamp, self.last_ns, frame)
        if out.fault is not None:
            self.faults(out.fault, out.detail)
        if out.apply is not None:
            self._apply(kind, out.apply)

    def _apply(self, kind: str, value: float) -> None:
        self.set_parameters([Parameter(f"control.{kind}", value=float(value))])

    def _fell(self, s) -> None:
        """The controller's fall latch closed on this state: say when and which limit
        (metrics.find_fall: the latch's own rule, worded as ``hopper run`` words it)."""
        p = self.ctl.p
        hip = s.y2 - self.ctl.m.r2 * math.cos(s.theta2)
        self.fall = find_fall([s.t], [s.theta2], [hip], p.fall_theta2, p.fall_hip)
        if self.fall is None:   # the latch and the rule disagree (they cannot): say so
            self.get_logger().error(f"fall latched at t = {self.ctl.t_fall:.3f} s")
            return
        f = self.fall
        cause = (f"|theta2| = {abs(f.theta2):.3f} rad > fall_theta2 = {p.fall_theta2} rad"
                 if f.cause == "theta2" else
                 f"hip at {f.hip_y:.3f} m < fall_hip = {p.fall_hip} m")
        self.fall_text = f"fell at t = {f.t:.3f} s (sim time): {cause}"
        self.get_logger().error(f"{self.fall_text}; passive safe output until ~/reset")
        self.diag.update()

    def _on_reset(self, _req, resp):
        self.ctl = HopperController(self.ctl.p, self.ctl.m, self.ctl.a)
        self.fall, self.fall_text = None, ""
        resp.success, resp.message = True, "controller reset"
        return resp

    def _on_estop(self, data: bytes) -> None:
        m = decode(data, "std_msgs/msg/Bool")
        if m is None:
            return self.faults("estop unreadable", "/hopper/estop is not a Bool")
        if m.data and not self.estop.active:
            self.estop.command(True)
            self.estop_at = self.last_ns  # every state after this one is answered safe
            self.diag.update()
            self.get_logger().warning("e-stop: safe output until ~/reset_estop")
        else:
            self.estop.command(bool(m.data))

    def _on_reset_estop(self, _req, resp):
        was = self.estop.active
        self.estop.reset()
        if was:
            self.ctl.reset()   # its events are stale: start again from the sensed state
            self.get_logger().info("e-stop reset: control resumes")
        self.diag.update()
        resp.success, resp.message = True, "e-stop reset" if was else "e-stop was not active"
        return resp

    # --- the state watchdog ---------------------------------------------------------
    def deadline(self) -> float | None:
        """Paced spin (spin.run): when the state watchdog must look again."""
        wd = self.states_wd
        return self.next_safe if wd.tripped and wd.timeout > 0 else wd.deadline()

    def on_deadline(self) -> None:
        now, wd = spin.monotonic(), self.states_wd
        was = wd.tripped
        if not wd.check(now):
            return
        tripped = not was
        self.cmd_pub.publish(wire.pack_command(max(self.last_ns, 0), 0.0, self.ctl.a.chi_min))
        self.phase_pub.publish(wire.phase_payload(SAFE))
        self.next_safe = now + self.safety.safe_repeat
        if tripped:  # output first: a log call can be slow (rosout, file)
            self.diag.update()
            line = self.gaps.record("state watchdog", now)
            if line is not None:
                self.get_logger().warning(f"no state for {1e3 * (now - wd.last):.1f} ms: safe "
                                          f"output [{line}]")

    def _state_arrived(self, ns: int) -> None:
        """Feed the watchdog; after a gap, a state older than the last one is a restarted sim."""
        if not self.states_wd.feed(spin.monotonic()):
            return
        if ns <= self.last_ns:
            self.restarts += 1
            self.get_logger().info(f"states again, from t = {ns / 1e9:.3f} s: the sim "
                                   "restarted; a fresh controller takes over")
            self.ctl.reset()
            self.states.clear()
            self.gate.held.clear()
            self.last_ns = -1
        self.diag.update()

    def _status(self) -> tuple[int, str]:
        if self.estop.active:
            return diagnostics.Diagnostics.WARN, "e-stop active (reset: ~/reset_estop)"
        if self.states_wd.tripped:
            return diagnostics.Diagnostics.WARN, "no state: safe output (tau 0, chi_min)"
        if self.ctl.phase == SAFE:
            what = self.fall_text or "fall detected"
            return diagnostics.Diagnostics.WARN, f"{what}: safe output until ~/reset"
        return diagnostics.Diagnostics.OK, "ok"

    def _diag_values(self) -> dict:
        return {"answered": self.answered, "dropped_states": self.states.dropped,
                "faults": self.faults.total, "estop": self.estop.active,
                "estop_triggers": self.estop.triggers, "estop_at_state_ns": self.estop_at,
                "watchdog_trips": self.states_wd.trips, "sim_restarts": self.restarts,
                "phase": self.ctl.phase, "speed": self.ctl.p.speed, "height": self.ctl.p.height,
                **self.boundary_values()}

    # --- states ---------------------------------------------------------------------
    def _on_js(self, data: bytes) -> None:
        got = wire.parse_joint_states(data)
        if got is None:
            return self.faults("state unreadable", "/joint_states of another layout without "
                                                   "the hopper's joints")
        ns, v = got
        if not self._plausible(ns, v, "/joint_states"):
            return
        self._state_arrived(ns)
        self._take(self.states.joint_states(ns, v, self.last_ns))

    def _on_odom(self, data: bytes) -> None:
        got = wire.parse_odom(data)
        if got is None:
            return self.faults("state unreadable", "/odom")
        if self._plausible(*got, "/odom"):
            self._take(self.states.odom(*got))

    def _on_contact(self, data: bytes) -> None:
        contact = wire.parse_contact(data)
        if contact is None:
            return self.faults("state unreadable", "/hopper/contact")
        self._take(self.states.contact(contact, self.last_ns))

    def _plausible(self, ns: int, values, topic: str) -> bool:
        """A stamp a sim can have made: a valid Time, not far ahead of the states answered.

        A single message stamped in the far future would otherwise become the last
        answered state, and every true state after it "old" (ignored) for good.
        """
        sec, nsec = values[0], values[1]
        if sec < 0 or not 0 <= nsec < cv.NS:
            self.faults("state stamp invalid", f"{topic}: sec {sec}, nanosec {nsec}")
            return False
        if self.last_ns > 0 and ns - self.last_ns > MAX_STAMP_JUMP_NS:
            self.faults("state stamped ahead", f"{topic}: {ns / 1e9:.3f} s after the last "
                        f"state, {self.last_ns / 1e9:.3f} s")
            return False
        return True

    def _take(self, sample: Sample | None) -> None:
        if sample is None:
            return
        if self.ready:
            self._answer(sample)
        else:
            self.stash.append(sample)

    def _gate(self) -> None:
        n, names = self.np.wait_for_subscribers, node_names(self.np.subscriber_nodes)
        if not self.ready and spin.subscribed(self, self.cmd_pub, n, names) and \
                spin.subscribed(self, self.phase_pub, n - 1, names):
            self.ready = True
            for sample in self.stash:
                self._answer(sample)
            self.stash.clear()
        if not self.listening.held and self.listening():
            # a reader drops what a writer sends before it has matched that writer
            self.ready_pub.publish(Empty())
            self.get_logger().info("matched the sim's state writers: ready (~/ready)")
        if self.ready and self.listening.held:
            self.gate_timer.cancel()

    def _answer(self, sample: Sample) -> None:
        ns, j, o = sample.ns, sample.joint_states, sample.odom
        if ns <= self.last_ns:
            # A steady stream of complete states older than the last answered one is
            # the sim's (the last was an outlier: another publisher's far stamp, or a
            # sim restarted without a gap the watchdog saw): follow it.
            self.behind += 1
            if self.behind < RESYNC_STATES:
                return
            self.get_logger().info(f"{self.behind} states older than t = "
                                   f"{self.last_ns / 1e9:.3f} s: following them from t = "
                                   f"{ns / 1e9:.3f} s with a fresh controller")
            self.restarts += 1
            self.ctl.reset()
            self.gate.held.clear()
            self.last_ns = -1
        self.behind = 0
        if self.last_ns > 0:
            self.dt_ns = ns - self.last_ns
        self.last_ns = ns
        for kind, value in self.gate.due(ns, self.dt_ns):
            self._apply(kind, value)
        contact = sample.contact
        chi_safe = self.ctl.a.chi_min
        if not wire.sensed_finite(j, o):
            self.faults("state non-finite", f"state at t = {ns / 1e9:.3f} s: passive safe output")
            tau, chi, phase = 0.0, chi_safe, SAFE
        elif self.estop.active:
            s = wire.sensed_from_messages(j, o, contact, self.sensed)
            tau, chi = self.estop.output(s, self.safety, chi_safe, self.ctl.a.tau_max)
            phase = SAFE
        else:
            tau, chi = self.ctl.update(wire.sensed_from_messages(j, o, contact, self.sensed))
            phase = self.ctl.phase
            if not spin.finite(tau, chi):  # never a NaN on the wire
                self.faults("command non-finite", f"controller gave tau={tau}, chi={chi}")
                tau, chi, phase = 0.0, chi_safe, SAFE
        self.cmd_pub.publish(wire.pack_command(ns, tau, chi))
        self.phase_pub.publish(wire.phase_payload(phase))
        self.answered += 1
        # after the answer, off lockstep's critical path: the sim steps meanwhile
        if self.fall is None and self.ctl.t_fall is not None:
            self._fell(self.sensed)

    def drain(self, executor) -> None:
        """Before exiting: the recorder has every command (repairs included)."""
        spin.await_acks(self, (self.cmd_pub, self.phase_pub), 4.0)
        self.diag.publish()
        self.diag.flush()

    def close(self) -> None:
        self.get_logger().info(f"answered {self.answered} states, dropped "
                               f"{self.states.dropped}, {self.faults.total} faults "
                               f"{self.faults.counts}, e-stops {self.estop.triggers}, "
                               f"watchdog trips {self.states_wd.trips}")


def main(argv: list[str] | None = None) -> int:
    return spin.run(ControllerNode, argv, __doc__, "controller")


if __name__ == "__main__":
    import sys
    sys.exit(main())
