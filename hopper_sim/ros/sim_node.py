"""``sim`` node: the Simulator on ROS topics, and the /clock of the whole system.

Publishes at the integrator rate (1 kHz): /joint_states, /odom, /hopper/contact,
/hopper/foot, /hopper/foot/wrench, /clock (every message stamped with the
state's sim time); applies the latest /hopper/command (JointState: effort[hip] =
tau, position[leg_actuator] = chi; its stamp names the state it answers).

Parameters (besides model.*, actuator.*, integrator.* of the params file):
  mode              realtime: paced to the wall clock, every tick stepped (late
                    ticks catch up); lockstep: state k+1 is computed when the
                    command stamped with state k's stamp arrives
  scenario          scenario name/file: its initial state and its ``set:``
                    overrides (applied on top of the ROS parameters)
  duration          stop after this sim time [s] (0: the scenario's, or forever)
  lockstep_timeout  [s] without the awaited command -> error, exit code 3 (a
                    diverging simulation: exit code 4)
  wait_for_subscribers  before the first state, wait until /joint_states, /odom
                    and /hopper/contact have this many matched subscriptions and
                    the other topics one fewer (-1: 1 in lockstep, 0 in realtime)
  start_paused      wait for ~/pause(false) before the first state
  hold_at           [s] (> 0): hold before publishing the first state with
                    t >= hold_at - dt/2 (its /clock is published) until hold_at
                    is moved past it or ~/pause(false); teleop's sync mode
  push_duration     [s] how long a /hopper/push force acts
  rt_priority       > 0: the node's threads (executor and DDS) run SCHED_FIFO at this
                    priority (needs root, CAP_SYS_NICE or an rtprio limit; else a
                    warning, no change)
  publish_markers, marker_rate  visualization_msgs/MarkerArray on /hopper/markers
  stats_file        write tick/latency statistics (JSON) there at exit
Services: ~/reset (std_srvs/Trigger: back to the initial state, sim time runs
on), ~/pause (std_srvs/SetBool).  Topic /hopper/push (geometry_msgs/WrenchStamped,
frame odom): force (x, z) [N] on the body CG for push_duration seconds.

Safety (``safety.*`` of the params file; status on /diagnostics, faults logged
once per burst): a command that cannot be read (another layout without the hip
and leg_actuator joints), holds a non-finite value, or is stamped ahead of the
newest published state is refused and counted; chi beyond the stroke is clamped
(the actuator's end stops).  Realtime: no accepted command for
``safety.command_timeout`` s of wall time -> the sim applies its own safe
command every tick (hopper_control.safety.safe_command on the current state:
chi = chi_min, body servoed upright in stance, leg held in line in flight) and
reports WARN until commands come back.  Lockstep: no answer within
lockstep_timeout -> ERROR, exit code 3.  A diverging integration (non-finite
state or |E| > integrator.max_energy) is caught in the step that produced it:
nothing of it is published, ERROR on /diagnostics, exit code 4.
"""
from __future__ import annotations

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from hopper_control.safety import FaultLog, SafetyParams, safe_command
from hopper_control.sensing import Sensed
from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ParameterError, SimParams
from hopper_sim.physics.sim import CommandError, SimulationDiverged, Simulator
from hopper_sim.ros import common as c
from hopper_sim.run import wire
from hopper_sim.run.runner import initial_state
from hopper_sim.run.scenario import load, split_overrides
from hopper_sim.run.wire import sensed_from_row

NODE_PARAMS = {"mode": "realtime", "scenario": "", "duration": 0.0, "lockstep_timeout": 5.0,
               "wait_for_subscribers": -1, "start_delay": 0.5, "start_paused": False,
               "hold_at": 0.0, "push_duration": 0.1, "rt_priority": 0,
               "publish_markers": False, "marker_rate": 30.0, "stats_file": ""}
CONTROLLER_INPUTS = (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT)


class _Stop(Exception):
    """The simulation cannot go on (it diverged): the node is finishing."""


class SimNode(c.HopperNode):
    def __init__(self):
        super().__init__("sim")
        defaults = c.group_defaults(*(getattr(SimParams(), g) for g in SimParams.GROUPS))
        safety_defaults = c.group_defaults(SafetyParams())
        v = c.declare(self, {**defaults, **safety_defaults, **NODE_PARAMS},
                      c.group_docs(*SimParams.GROUPS.values(), SafetyParams),
                      read_only=("mode", "scenario"))
        self.safety = SafetyParams.from_mapping({k.split(".", 1)[1]: v[k]
                                                 for k in safety_defaults})
        if v["mode"] not in ("realtime", "lockstep"):
            raise ParameterError(f"mode must be 'realtime' or 'lockstep', got {v['mode']!r}")
        params = SimParams.from_ros_params({k: v[k] for k in defaults})
        initial, duration = {"rest": 1}, float(v["duration"])
        if v["scenario"]:
            sc = load(v["scenario"])
            sim_o, _ = split_overrides(c.scenario_overrides(v["scenario"]))
            params = params.with_overrides(sim_o)
            self.set_parameters([Parameter(k, value=x) for k, x in sim_o.items()])
            initial, duration = sc.initial, duration or sc.duration
        self.p = v
        warm = Simulator(params)  # load the compiled kernels now, not on the first tick
        warm.step(0.0, None, push=(1.0, 0.0))
        warm.step_fast(0.0, params.actuator.chi_min)
        self.sim = Simulator(params)
        self.initial = initial_state(self.sim, initial)
        self.sim.reset(self.initial)
        self.lockstep = v["mode"] == "lockstep"
        self.n_total = round(duration * params.integrator.rate_hz) if duration > 0 else None
        self.add_on_set_parameters_callback(self._on_params)
        # wire.STATE's publishing order: the controller's inputs first
        assert tuple(w.topic for w in wire.STATE[:3]) == CONTROLLER_INPUTS
        self.topics = [(w.topic, self.create_publisher(c.msg_class(w.msgtype), w.topic,
                                                       c.SENSOR_QOS)) for w in wire.STATE]
        self.clock_pub = self.create_publisher(c.msg_class(wire.CLOCK.msgtype), cv.TOPIC_CLOCK,
                                               c.CLOCK_QOS)
        self.cmd_sub = self.create_subscription(c.msg_class(wire.COMMAND.msgtype),
                                                cv.TOPIC_COMMAND, self._on_command,
                                                c.COMMAND_IN_QOS, raw=True)
        self.create_subscription(WrenchStamped, cv.TOPIC_PUSH, self._on_push, c.SETPOINT_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self.markers = c.Markers(self, self.sim) if v["publish_markers"] else None
        # loop state: k = states published; a computed state waits in self.row
        self.k, self.row, self.ready = 0, self.sim.record_row(), True
        self.cmd = (0.0, self.initial.chi)
        self.cmd_ns = -1
        self.last_emitted_ns = -1
        self.push, self.push_ticks, self.reset_requested = (0.0, 0.0), 0, False
        self.started, self.last_emit, self.call_soon = False, None, False
        self.ready_since = None
        self.paused = bool(v["start_paused"])
        self.holding = False
        self.awaited_ns = None      # lockstep: stamp whose command we wait for
        self.last_progress = c.monotonic()
        self.emit_wall = {}         # stamp -> wall time, for the round trip
        self.stats = {"period": c.Hist(), "rtt": c.Hist(), "late": c.Hist(), "stale": 0,
                      "catchup": 0, "bad_commands": 0, "command_timeouts": 0, "safe_ticks": 0}
        self.faults = c.Faults(self, self.safety.log_quiet)
        self.gaps = FaultLog(quiet=self.safety.log_quiet)  # watchdog trips: logged per burst
        self.last_cmd_wall: float | None = None
        self.cmd_lost_since: float | None = None   # realtime: the command watchdog tripped
        self.error: str | None = None               # the reason the simulation stopped
        self.sensed = Sensed()
        self.diag = c.Diagnostics(self, "sim", self.safety.diag_period, self._diag_values,
                                  self._status, lambda: c.t_to_ns(self.row[0]))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        c.set_rt_priority(self, int(v["rt_priority"]))
        self.create_timer(0.005 if self.lockstep else 0.1, self._watchdog, clock=steady)

    # --- parameters --------------------------------------------------------------
    def _on_params(self, params):
        sim_o = {p.name: p.value for p in params if p.name.split(".")[0] in SimParams.GROUPS}
        safety_o = {p.name.split(".", 1)[1]: p.value for p in params
                    if p.name.startswith("safety.")}
        try:
            new = self.sim.params.with_overrides(sim_o) if sim_o else None
            safety = self.safety.replace(**safety_o)
        except (ParameterError, TypeError, ValueError) as exc:
            self.faults("parameter refused", str(exc))
            return c.result(False, str(exc))
        self.safety = safety
        c.apply_safety(self, safety)
        if new is not None:
            self.sim.set_params(new)
        for p in params:
            if p.name == "hold_at":
                self.p["hold_at"] = float(p.value)
                self.call_soon = True
            elif p.name == "duration":
                rate = self.sim.params.integrator.rate_hz
                self.n_total = round(p.value * rate) if p.value > 0 else None
            if p.name in self.p:
                self.p[p.name] = p.value
        return c.result()

    # --- inputs --------------------------------------------------------------------
    def _refuse(self, key: str, detail: str) -> None:
        self.stats["bad_commands"] += 1
        self.faults(key, detail)

    def _on_command(self, data: bytes) -> None:
        got = wire.parse_command(data)
        if got is None:
            return self._refuse("command unreadable", "a JointState without the hip effort and "
                                "the leg_actuator position")
        ns, tau, chi = got
        if not c.finite(chi, tau):
            return self._refuse("command non-finite", f"tau = {tau}, chi = {chi}")
        if ns == 0 and not self.lockstep:
            ns = self.cmd_ns        # unstamped (ros2 topic pub): apply now
        elif ns > self.last_emitted_ns:
            return self._refuse("command stamped ahead", f"stamp {ns / 1e9:.6f} s answers no "
                                "published state (a restarted sim, or another publisher)")
        elif ns <= self.cmd_ns:
            return                  # a repeat (the controller's watchdog), or overtaken
        a = self.sim.params.actuator
        if not a.chi_min <= chi <= a.chi_max:
            self.faults("command clamped", f"chi = {chi} m outside the stroke "
                                           f"[{a.chi_min}, {a.chi_max}] m")
            chi = min(max(chi, a.chi_min), a.chi_max)
        self.last_cmd_wall = c.monotonic()
        if self.cmd_lost_since is not None:
            self.cmd_lost_since = None
            self.diag.update()
        if ns != self.cmd_ns:
            sent = self.emit_wall.pop(ns, None)
            if sent is not None:
                self.stats["rtt"].add(c.monotonic() - sent)
        self.cmd, self.cmd_ns = (tau, chi), ns
        if self.awaited_ns is not None and ns == self.awaited_ns:
            self.awaited_ns = None
            self.last_progress = c.monotonic()
            if self.n_total is not None and self.k >= self.n_total:
                self._done()
            else:
                try:
                    self._compute()
                except _Stop:
                    return
                self._try_emit()

    def _on_push(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force
        if c.finite(f.x, f.z):
            self.push = (f.x, f.z)
            self.push_ticks = max(1, round(self.p["push_duration"] / self.sim.dt))

    def _on_reset(self, _req, resp):
        self.reset_requested = True
        resp.success, resp.message = True, "reset at the next tick"
        return resp

    def _on_pause(self, req, resp):
        self.paused = bool(req.data)
        resp.success, resp.message = True, f"{'paused' if self.paused else 'running'} at " \
                                            f"t = {self.sim.t:.3f} s"
        if not self.paused:
            self._resume()
        return resp

    # --- the loop ------------------------------------------------------------------
    def _compute(self) -> None:
        """State k from state k-1 under the latest command."""
        sim = self.sim
        try:
            if self.reset_requested:
                self.reset_requested = False
                sim.reset(self.initial.replace(t=sim.t + sim.dt))
            elif self.push_ticks:
                self.push_ticks -= 1
                sim.step(self.cmd[0], self.cmd[1], push=self.push)
            else:
                sim.step_fast(self.cmd[0], self.cmd[1])
        except SimulationDiverged as exc:
            self.error = str(exc).split("; last good state")[0]
            self.diag.update()     # ERROR at once; the bad state is never published
            self.finish(4, str(exc))
            raise _Stop from exc
        self.row = sim.record_row()
        self.ready = True

    def _held(self) -> bool:
        hold = self.p["hold_at"]
        return self.paused or (hold > 0 and self.row[0] >= hold - 0.5 * self.sim.dt)

    def _try_emit(self) -> bool:
        if self._held():
            if not self.holding:
                self.holding = True
                self._publish_clock()
            return False
        self._emit()
        return True

    def _publish_clock(self) -> None:
        self.clock_pub.publish(wire.clock_payload(wire.row_stamp_ns(self.row)))

    def _emit(self) -> None:
        row = self.row
        ns = wire.row_stamp_ns(row)
        payloads = wire.state_payloads(row)
        now = c.monotonic()
        self.last_emitted_ns = ns
        self.emit_wall[ns] = now
        if len(self.emit_wall) > 64:
            self.emit_wall.pop(next(iter(self.emit_wall)))
        for (_, pub), data in zip(self.topics, payloads):
            pub.publish(data)
        self.clock_pub.publish(wire.clock_payload(ns))
        if self.markers is not None:
            self.markers.update(row, self.k)
        self.k += 1
        self.ready = False
        self.holding = False
        if self.lockstep:
            self.awaited_ns = ns
        else:
            if self.last_emit is not None:
                self.stats["period"].add(now - self.last_emit)
            self.last_emit = now

    def _start_ready(self) -> bool:
        n = self.p["wait_for_subscribers"]
        n = (1 if self.lockstep else 0) if n < 0 else n
        for i, (_, pub) in enumerate(self.topics):
            if pub.get_subscription_count() < (n if i < 3 else n - 1):
                return False
        return not self.lockstep or self.cmd_sub.get_publisher_count() > 0

    def _start(self) -> None:
        self.started = True
        self.t0 = self.wall0 = c.monotonic()
        self.last_emit = None
        self.last_progress = self.t0
        self.get_logger().info(f"started ({self.p['mode']}, "
                               f"{'forever' if self.n_total is None else self.n_total} ticks)")
        if self.lockstep:
            self._try_emit()

    def _resume(self) -> None:
        self.last_progress = c.monotonic()
        if not self.started:
            return
        if not self.lockstep:
            self.t0 = c.monotonic() - self.k * self.sim.dt  # the wall clock restarts here
            self.last_emit = None
            if self.last_cmd_wall is not None:  # a pause is not a lost controller
                self.last_cmd_wall = self.t0 + self.k * self.sim.dt
        elif self.ready and self.awaited_ns is None:
            self._try_emit()

    def _realtime_tick(self) -> None:
        if not self.started or self.exit_code is not None:
            return
        if self.holding and not self._held():
            self._resume()  # hold_at moved on
        dt = self.sim.dt
        now = c.monotonic()
        due = int((now - self.t0) / dt + 0.2) + 1   # states due by now (0.2 tick early ok)
        burst = 0
        while self.k < due and burst < 20:
            if self.n_total is not None and self.k >= self.n_total:
                return self._done()
            if not self.ready:
                if self._commands_lost(now):
                    self.cmd = safe_command(sensed_from_row(self.row, self.sensed),
                                            self.safety.Kp_safe, self.safety.Kv_safe,
                                            self.sim.params.actuator.chi_min)
                    self.stats["safe_ticks"] += 1
                elif self.cmd_ns != self.last_stamp_ns():
                    self.stats["stale"] += 1
                try:
                    self._compute()
                except _Stop:
                    return
            if not self._try_emit():
                return
            self.stats["late"].add(max(0.0, now - self.t0 - (self.k - 1) * dt))
            burst += 1
        if burst > 1:
            self.stats["catchup"] += burst - 1

    def _commands_lost(self, now: float) -> bool:
        """Realtime command watchdog: no accepted command for safety.command_timeout."""
        if self.cmd_lost_since is not None:
            return True
        timeout = self.safety.command_timeout
        last = self.last_cmd_wall if self.last_cmd_wall is not None else self.t0
        if timeout > 0 and now - last > timeout:
            self.cmd_lost_since = now
            self.stats["command_timeouts"] += 1
            self.diag.update()   # the report first: a log call can take tens of ms
            line = self.gaps.record("command watchdog", now)
            if line is not None:
                self.get_logger().warning(f"no command for {1e3 * (now - last):.1f} ms: the sim "
                                          f"applies its safe command [{line}]")
            return True
        return False

    def _status(self) -> tuple[int, str]:
        if self.error is not None:
            return c.Diagnostics.ERROR, self.error
        if self.cmd_lost_since is not None:
            return c.Diagnostics.WARN, "no command: the sim applies its safe command"
        if self.started and self.exit_code is None and self._held():
            return c.Diagnostics.OK, "paused"
        return c.Diagnostics.OK, "ok" if self.exit_code is None else "finished"

    def _diag_values(self) -> dict:
        s = self.stats
        out = {"mode": self.p["mode"], "states": self.k, "sim_time": round(self.row[0], 6),
               "bad_commands": s["bad_commands"], "command_timeouts": s["command_timeouts"],
               "safe_ticks": s["safe_ticks"], "stale_commands": s["stale"],
               "catchup_ticks": s["catchup"]}
        out.update({f"fault: {k}": n for k, n in sorted(self.faults.counts.items())})
        return out

    def deadline(self) -> float | None:
        """Realtime: when the next state is due (common.run sleeps until then)."""
        if self.lockstep or not self.started or self.paused or self.exit_code is not None:
            return None
        if self.holding:
            return c.monotonic() + 0.002  # look again soon: hold_at may have moved on
        return self.t0 + self.k * self.sim.dt

    def on_deadline(self) -> None:
        self._realtime_tick()

    def last_stamp_ns(self) -> int:
        return c.t_to_ns(self.row[0])

    def _watchdog(self) -> None:
        if self.exit_code is not None:
            return
        if not self.started:
            if not self._start_ready():
                self.ready_since = None
            elif self.ready_since is None:
                self.ready_since = c.monotonic()
            elif not self.paused and c.monotonic() - self.ready_since >= self.p["start_delay"]:
                self._start()
            if not self.started and self.lockstep and not self.paused and \
                    c.monotonic() - self.last_progress > self.p["lockstep_timeout"]:
                self.finish(3, "lockstep: no controller (no matched /hopper/command publisher, "
                               "or too few subscribers on the sensor topics) after "
                               f"{self.p['lockstep_timeout']} s")
            return
        if self.call_soon:
            self.call_soon = False
            if self.lockstep and self.ready and self.awaited_ns is None:
                self._try_emit()
        if self.holding:
            self._publish_clock()  # so that a late /clock subscriber sees the hold
            self.last_progress = c.monotonic()
        elif self.lockstep and self.awaited_ns is not None and \
                c.monotonic() - self.last_progress > self.p["lockstep_timeout"]:
            self.error = (f"lockstep: no /hopper/command for the state at t = "
                          f"{self.awaited_ns / 1e9:.3f} s within lockstep_timeout = "
                          f"{self.p['lockstep_timeout']} s")
            self.diag.update()
            self.finish(3, self.error)

    def _done(self) -> None:
        self.finish(0, f"done: {self.k} states, t = {self.row[0]:.3f} s")

    def drain(self, executor) -> None:
        """Before exiting: every reliable reader has all samples (repairs included)."""
        from rclpy.duration import Duration
        # A lost peer never acks (until its lease ends, ~20 s): after a failure, wait less.
        end = c.monotonic() + (5.0 if not self.exit_code else 1.0)
        for _, pub in self.topics:
            pub.wait_for_all_acked(Duration(seconds=max(0.0, end - c.monotonic())))
        self.diag.publish()
        self.diag.flush()

    def finish(self, code: int = 0, message: str = "") -> None:
        if self.exit_code is None:
            self.wall_end = c.monotonic()
        super().finish(code, message)

    def close(self) -> None:
        wall = getattr(self, "wall_end", c.monotonic()) - getattr(self, "wall0", c.monotonic())
        sim_s = self.k * self.sim.dt
        s = self.stats
        out = {"mode": self.p["mode"], "states": self.k, "sim_s": sim_s, "wall_s": wall,
               "rtf": sim_s / wall if wall > 0 else 0.0, "period": s["period"].summary_ms(),
               "rtt": s["rtt"].summary_ms(), "late": s["late"].summary_ms(),
               "stale_commands": s["stale"], "catchup_ticks": s["catchup"],
               "bad_commands": s["bad_commands"], "command_timeouts": s["command_timeouts"],
               "safe_ticks": s["safe_ticks"], "faults": dict(self.faults.counts),
               "error": self.error, "exit_code": self.exit_code}
        c.write_json(self.p["stats_file"], out)
        self.get_logger().info(f"{self.k} states in {wall:.2f} s wall ({out['rtf']:.2f}x), "
                               f"round trip p50 {out['rtt']['p50_ms']:.3f} ms")


def main(argv: list[str] | None = None) -> int:
    def make() -> SimNode:
        try:
            return SimNode()
        except (SimulationDiverged, CommandError) as exc:
            raise ValueError(str(exc)) from exc
    return c.run(make, argv, __doc__)


if __name__ == "__main__":
    import sys
    sys.exit(main())
