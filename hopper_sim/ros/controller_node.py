"""``controller`` node: hosts hopper_control.HopperController, unchanged.

Inputs: /joint_states, /odom and /hopper/contact; once all three of one state
are in (same stamp; contact, which has no stamp, pairs with the /joint_states
it follows), the controller gets them through
``wire.sensed_from_messages`` -- the conversion the headless runner
uses -- and /hopper/command (stamped with that state's stamp) and
/hopper/controller_phase (UInt8) go out within the same callback.

Time: the controller's time is the stamp of the state it answers (its
/diagnostics carry the last one), so it needs no /clock; ``use_sim_time:=true``
works as well, and only adds rclpy's /clock callback every tick.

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
``rt_priority`` > 0: the node's threads run SCHED_FIFO (as the sim's).
Service ~/reset (std_srvs/Trigger): a fresh controller with the current parameters.

Safety (hopper_control.safety; every fault counted on /diagnostics and logged
once per burst):
* setpoints are checked against ``limits.*``: NaN/inf, absurd magnitudes (beyond
  ``limits.absurd_factor`` x the limit) and a wrong frame_id (/cmd_vel: base_link,
  /hopper/desired_position: odom, or empty) are rejected, values beyond a limit
  clamped to it; ``ros2 param set`` of control.speed/height/position outside the
  limits, and any parameter its group refuses, is refused with the reason.
* a state that cannot be read or holds a non-finite value is not given to the
  controller; its answer is the passive safe output (tau = 0, chi = chi_min).
* e-stop: std_msgs/Bool True on /hopper/estop latches it (False does not
  release it); until ~/reset_estop (std_srvs/Trigger) every answer is the safe
  output of safety.safe_command -- thrust stopped (chi = chi_min), body servoed
  upright in stance, leg held in line with the body in flight -- phase SAFE.
* state watchdog: no state for ``safety.state_timeout`` s of wall time -> the
  passive safe output (tau = 0: there is no state to servo on; chi = chi_min),
  stamped with the last state's stamp and repeated every ``safety.safe_repeat``
  s, phase SAFE, /diagnostics WARN.  A state older than the last answered one
  after such a gap means the sim restarted: a fresh controller takes over.
  ``lockstep:=true`` turns the watchdog off (there the sim waits for us, so a
  late state is the sim paused or finished, not a fault).
"""
from __future__ import annotations

from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from hopper_control.controller import HopperController
from hopper_control.params import ControllerParams
from hopper_control.safety import (
    CLAMPED,
    OK,
    REJECTED,
    EStop,
    FaultLog,
    SafetyParams,
    SetpointLimits,
    safe_command,
    validate_setpoint,
)
from hopper_control.sensing import Sensed
from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ActuatorParams, ModelParams, ParameterError
from hopper_sim.ros import common as c
from hopper_sim.run import wire
from hopper_sim.run.scenario import split_overrides

SAFE = int(cv.ControllerPhase.SAFE)

NODE_PARAMS = {"scenario": "", "cmd_vel_stamped": True, "wait_for_subscribers": 1,
               "rt_priority": 0, "lockstep": False}
GROUPS = {"control": ControllerParams, "model": ModelParams, "actuator": ActuatorParams,
          "limits": SetpointLimits, "safety": SafetyParams}
#: setpoint kind -> the frame_id its stamped message must carry (or "")
SETPOINT_FRAMES = {"speed": cv.FRAME_BASE, "position": cv.FRAME_ODOM, "height": None}
#: stamped setpoints waiting for their time: more than this is a flood, not a schedule
HELD_MAX = 1000


class ControllerNode(c.HopperNode):
    drain_before_deadline = True   # the state watchdog: not our own lag taken for silence
    def __init__(self):
        super().__init__("controller")
        defaults = c.group_defaults(*(cls() for cls in GROUPS.values()))
        v = c.declare(self, {**defaults, **NODE_PARAMS}, c.group_docs(*GROUPS.values()),
                      read_only=("scenario", "cmd_vel_stamped", "lockstep"))
        if v["scenario"]:
            sim_o, ctl_o = split_overrides(c.scenario_overrides(v["scenario"]))
            over = {k: x for k, x in sim_o.items() if k.split(".")[0] in GROUPS}
            over.update({f"control.{k}": x for k, x in ctl_o.items()})
            v.update(over)
            self.set_parameters([Parameter(k, value=x) for k, x in over.items()])
        g = {name: cls.from_mapping({k.split(".", 1)[1]: v[k] for k in defaults
                                     if k.startswith(name + ".")}) for name, cls in GROUPS.items()}
        self.ctl = HopperController(g["control"], g["model"], g["actuator"])
        self.limits, self.safety = g["limits"], g["safety"]
        self.faults = c.Faults(self, self.safety.log_quiet)
        self.gaps = FaultLog(quiet=self.safety.log_quiet)  # watchdog trips: logged per burst
        self.estop = EStop()
        self.estop_at = -1
        self.watchdog_on = not v["lockstep"]
        self.last_state_wall: float | None = None
        self.stale_since: float | None = None   # wall time the state watchdog tripped
        self.next_safe = 0.0
        self.trips = 0
        self.restarts = 0
        for contact in (False, True):  # load the compiled helpers now, not on the first state
            try:
                HopperController(g["control"], g["model"], g["actuator"]).update(
                    Sensed(w=g["model"].k0, chi=g["actuator"].chi_min, contact=contact))
            except Exception:
                pass
        self.wait_n = int(v["wait_for_subscribers"])
        c.set_rt_priority(self, int(v["rt_priority"]))
        self.add_on_set_parameters_callback(self._on_params)
        for codec, cb in ((wire.JOINT_STATES, self._on_js), (wire.ODOM, self._on_odom),
                          (wire.CONTACT, self._on_contact)):
            self.create_subscription(c.msg_class(codec.msgtype), codec.topic, cb,
                                     c.CONTROL_IN_QOS, raw=True)
        self.cmd_pub = self.create_publisher(c.msg_class(wire.COMMAND.msgtype), cv.TOPIC_COMMAND,
                                             c.COMMAND_QOS)
        self.phase_pub = self.create_publisher(c.msg_class(wire.CONTROLLER_PHASE.msgtype),
                                               cv.TOPIC_CONTROLLER_PHASE, c.COMMAND_QOS)
        stamped = bool(v["cmd_vel_stamped"])
        self.create_subscription(
            TwistStamped if stamped else Twist, cv.TOPIC_CMD_VEL,
            lambda m: self._setpoint("speed", m.twist.linear.x, c.stamp_ns(m.header.stamp),
                                     m.header.frame_id)
            if stamped else self._setpoint("speed", m.linear.x, 0), c.SETPOINT_QOS)
        self.create_subscription(Float64, cv.TOPIC_DESIRED_HEIGHT,
                                 lambda m: self._setpoint("height", m.data, 0), c.SETPOINT_QOS)
        self.create_subscription(
            PointStamped, cv.TOPIC_DESIRED_POSITION,
            lambda m: self._setpoint("position", m.point.x, c.stamp_ns(m.header.stamp),
                                     m.header.frame_id),
            c.SETPOINT_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_subscription(Bool, cv.TOPIC_ESTOP, self._on_estop, c.ESTOP_QOS)
        self.create_service(Trigger, "~/reset_estop", self._on_reset_estop)
        self.js, self.od, self.ct, self.last_js, self.early = {}, {}, {}, -1, None
        self.held: list[tuple[int, str, float]] = []
        self.sensed = Sensed()
        self.last_ns, self.dt_ns = -1, 1_000_000
        self.ready, self.stash = False, []
        self.counts = {"answered": 0, "dropped": 0}
        self.gate = self.create_timer(0.002, self._gate,
                                      clock=Clock(clock_type=ClockType.STEADY_TIME))
        # stamped with the sim time of the last state, as the sim stamps its own: the
        # controller's time is its states' (no /clock needed, see the module doc)
        self.diag = c.Diagnostics(self, "controller", self.safety.diag_period, self._diag_values,
                                  self._status, lambda: max(self.last_ns, 0))

    # --- parameters ------------------------------------------------------------
    def _on_params(self, params):
        ch = {name: {} for name in GROUPS}
        for p in params:
            group, _, key = p.name.partition(".")
            if group in ch:
                ch[group][key] = p.value
        try:
            for kind in ("speed", "height", "position"):
                if kind in ch["control"]:
                    verdict = validate_setpoint(kind, ch["control"][kind], self.limits)
                    if verdict.action != OK:
                        raise ParameterError(f"control.{kind}: {verdict.reason} (limits.*)")
            new_p = self.ctl.p.replace(**ch["control"])
            model = ModelParams.from_mapping({**self.ctl.m.as_dict(), **ch["model"]})
            act = ActuatorParams.from_mapping({**self.ctl.a.as_dict(), **ch["actuator"]})
            limits = self.limits.replace(**ch["limits"])
            safety = self.safety.replace(**ch["safety"])
        except (ParameterError, TypeError, ValueError) as exc:
            self.faults("parameter refused", str(exc))
            return c.result(False, str(exc))
        self.limits, self.safety = limits, safety
        c.apply_safety(self, safety)
        if ch["control"]:
            self.ctl.set(**ch["control"])
            assert self.ctl.p == new_p
        if ch["model"] or ch["actuator"]:
            self.ctl.set_model(model, act)
        return c.result()

    def _setpoint(self, kind: str, value: float, stamp: int, frame: str | None = None) -> None:
        expected = SETPOINT_FRAMES[kind] if frame is not None else None  # unstamped: no frame
        verdict = validate_setpoint(kind, value, self.limits, frame, expected)
        if verdict.action == REJECTED:
            return self.faults(f"{kind} setpoint rejected", verdict.reason)
        if verdict.action == CLAMPED:
            self.faults(f"{kind} setpoint clamped", verdict.reason)
        value = verdict.value
        if stamp == 0 or stamp <= self.last_ns:
            self._apply(kind, value)
        elif len(self.held) >= HELD_MAX:
            self.faults(f"{kind} setpoint rejected", f"{HELD_MAX} stamped setpoints already "
                                                     "wait for their time")
        else:
            self.held.append((stamp, kind, value))
            self.held.sort(key=lambda h: h[0])

    def _apply(self, kind: str, value: float) -> None:
        self.set_parameters([Parameter(f"control.{kind}", value=float(value))])

    def _on_reset(self, _req, resp):
        self.ctl = HopperController(self.ctl.p, self.ctl.m, self.ctl.a)
        resp.success, resp.message = True, "controller reset"
        return resp

    # --- e-stop and watchdog ------------------------------------------------------------
    def _on_estop(self, msg: Bool) -> None:
        if msg.data and not self.estop.active:
            self.estop.command(True)
            self.estop_at = self.last_ns  # every state after this one is answered safe
            self.diag.update()
            self.get_logger().warning("e-stop: safe output until ~/reset_estop")
        else:
            self.estop.command(bool(msg.data))

    def _on_reset_estop(self, _req, resp):
        was = self.estop.active
        self.estop.reset()
        if was:
            self.ctl.reset()   # its events are stale: start again from the sensed state
            self.get_logger().info("e-stop reset: control resumes")
        self.diag.update()
        resp.success, resp.message = True, "e-stop reset" if was else "e-stop was not active"
        return resp

    def deadline(self) -> float | None:
        """Paced spin (common.run): when the state watchdog must look again."""
        if not self.watchdog_on or self.last_state_wall is None or \
                not self.safety.state_timeout > 0:
            return None
        if self.stale_since is None:
            return self.last_state_wall + self.safety.state_timeout
        return self.next_safe

    def on_deadline(self) -> None:
        now = c.monotonic()
        tripped = self.stale_since is None
        if tripped:
            if now - self.last_state_wall < self.safety.state_timeout:
                return
            self.stale_since = now
            self.trips += 1
        self.cmd_pub.publish(wire.pack_command(max(self.last_ns, 0), 0.0, self.ctl.a.chi_min))
        self.phase_pub.publish(wire.phase_payload(SAFE))
        self.next_safe = now + self.safety.safe_repeat
        if tripped:  # output first: a log call can take tens of ms (rosout, file)
            self.diag.update()
            line = self.gaps.record("state watchdog", now)
            if line is not None:
                self.get_logger().warning(f"no state for {1e3 * (now - self.last_state_wall):.1f}"
                                          f" ms: safe output [{line}]")

    def _state_arrived(self, ns: int) -> None:
        """Feed the watchdog; after a gap, a state older than the last one is a restarted sim."""
        self.last_state_wall = c.monotonic()
        if self.stale_since is None:
            return
        if ns <= self.last_ns:
            self.restarts += 1
            self.get_logger().info(f"states again, from t = {ns / 1e9:.3f} s: the sim "
                                   "restarted; a fresh controller takes over")
            self.ctl.reset()
            self.js.clear(), self.od.clear(), self.ct.clear()
            self.held.clear()
            self.last_js = self.last_ns = -1
            self.early = None
        self.stale_since = None
        self.diag.update()

    def _status(self) -> tuple[int, str]:
        if self.estop.active:
            return c.Diagnostics.WARN, "e-stop active (reset: ~/reset_estop)"
        if self.stale_since is not None:
            return c.Diagnostics.WARN, "no state: safe output (tau 0, chi_min)"
        if self.ctl.phase == SAFE:
            return c.Diagnostics.WARN, "fall detected: safe output until ~/reset"
        return c.Diagnostics.OK, "ok"

    def _diag_values(self) -> dict:
        out = {"answered": self.counts["answered"], "dropped_states": self.counts["dropped"],
               "faults": self.faults.total, "estop": self.estop.active,
               "estop_triggers": self.estop.triggers, "estop_at_state_ns": self.estop_at,
               "watchdog_trips": self.trips,
               "sim_restarts": self.restarts, "phase": self.ctl.phase,
               "speed": self.ctl.p.speed, "height": self.ctl.p.height}
        out.update({f"fault: {k}": n for k, n in sorted(self.faults.counts.items())})
        return out

    # --- samples ---------------------------------------------------------------
    def _on_js(self, data: bytes) -> None:
        got = wire.parse_joint_states(data)
        if got is None:
            return self.faults("state unreadable", "/joint_states of another layout without "
                                                   "the hopper's joints")
        ns, v = got
        self._state_arrived(ns)
        self.js[ns] = v
        if ns > self.last_js:
            self.last_js = ns
            if self.early is not None:
                self.ct[ns], self.early = self.early, None
        self._try(ns)

    def _on_odom(self, data: bytes) -> None:
        got = wire.parse_odom(data)
        if got is None:
            return self.faults("state unreadable", "/odom")
        ns, v = got
        self.od[ns] = v
        self._try(ns)

    def _on_contact(self, data: bytes) -> None:
        """Contact has no stamp: it belongs to the newest /joint_states without one.

        The sim publishes /joint_states, /odom, /hopper/contact of a state back to
        back, and a node's messages reach a subscriber in publishing order (one
        shared-memory/UDP port); a contact that comes first waits for its state.
        """
        contact = wire.parse_contact(data)
        if contact is None:
            return
        ns = self.last_js
        if ns > self.last_ns and ns not in self.ct:
            self.ct[ns] = contact
            self._try(ns)
        else:
            self.early = contact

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
        chi_safe = self.ctl.a.chi_min
        if not wire.sensed_finite(j, o):
            self.faults("state non-finite", f"state at t = {ns / 1e9:.3f} s: passive safe output")
            tau, chi, phase = 0.0, chi_safe, SAFE
        elif self.estop.active:
            s = wire.sensed_from_messages(j, o, contact, self.sensed)
            tau, chi = safe_command(s, self.safety.Kp_safe, self.safety.Kv_safe, chi_safe)
            phase = SAFE
        else:
            tau, chi = self.ctl.update(wire.sensed_from_messages(j, o, contact, self.sensed))
            phase = self.ctl.phase
            if not c.finite(tau, chi):  # never a NaN on the wire
                self.faults("command non-finite", f"controller gave tau={tau}, chi={chi}")
                tau, chi, phase = 0.0, chi_safe, SAFE
        self.cmd_pub.publish(wire.pack_command(ns, tau, chi))
        self.phase_pub.publish(wire.phase_payload(phase))
        self.counts["answered"] += 1

    def drain(self, executor) -> None:
        """Before exiting: the recorder has every command (repairs included)."""
        from rclpy.duration import Duration
        for pub in (self.cmd_pub, self.phase_pub):
            pub.wait_for_all_acked(Duration(seconds=2.0))
        self.diag.publish()
        self.diag.flush()

    def close(self) -> None:
        self.get_logger().info(f"answered {self.counts['answered']} states, "
                               f"dropped {self.counts['dropped']}, {self.faults.total} faults "
                               f"{self.faults.counts}, e-stops {self.estop.triggers}, "
                               f"watchdog trips {self.trips}")


def main(argv: list[str] | None = None) -> int:
    return c.run(ControllerNode, argv, __doc__)


if __name__ == "__main__":
    import sys
    sys.exit(main())
