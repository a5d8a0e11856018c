"""``sim`` node: the Simulator on ROS topics, and the /clock of the whole system.

Publishes at the integrator rate (1 kHz): /joint_states, /odom, /hopper/contact,
/hopper/foot, /hopper/foot/wrench, /clock (every message stamped with the
state's sim time); applies the latest /hopper/command (JointState: effort[hip] =
the hip's effort, -tau (conventions.py), position[leg_actuator] = chi; its stamp
names the state it answers).

Modes: ``realtime`` paces states to the wall clock (``sim_loop.Pacer``: late
ticks catch up); ``lockstep`` computes state k+1 when the command stamped with
state k's stamp arrives.  The first state waits for the word of the nodes named
(``recorder``: its ~/recorded, either mode; ``controller``: its ~/ready, lockstep)
that their readers have matched ours.  Parameters: model.*, actuator.*, integrator.*,
safety.* of the params file, and the node's own (``node_params.SimNodeParams``:
mode, scenario, duration, holds, pushes, markers, ...; ``hopper sim --help``).
Services: ~/reset (std_srvs/Trigger: back to the initial state, sim time runs
on), ~/pause (std_srvs/SetBool; false also releases a ``hold_at`` hold).
/hopper/push (geometry_msgs/WrenchStamped, frame odom): force (x, z) [N] on the
body CG for push_duration seconds, clamped to push_force_max.

The robot model: /robot_description (std_msgs/String, transient local: the URDF of
the running model, hopper_sim.model.urdf, again after a model parameter change)
always; /tf_static and /tf (odom -> base_link and the link frames, at
VIZ_RATE_HZ, hopper_sim.run.frames) when ``tf2_msgs`` imports -- it has no PyPI
wheel, a real Jazzy install has it.  Without it, run robot_state_publisher on
/robot_description and /joint_states, or draw from a bag (the recorder writes
the frames).

Safety (status on /diagnostics, every input counted, faults logged once per
burst): commands go through ``sim_loop.CommandGate`` (unreadable, non-finite
or stamped ahead of the newest state: refused; beyond the stroke or the hip
motor's tau_max: clamped); the physics core saturates the torque in any case.
Realtime: no accepted command for ``safety.command_timeout`` -> the sim applies
its own ``hopper_control.safety.safe_command`` every tick and reports WARN; before
the first command it applies the same and reports "waiting for a controller" (OK):
the watchdog trips only after commands have flowed.
Lockstep: no controller within discovery_timeout before the first state, or no
answer within lockstep_timeout after it -> ERROR, exit code 3.  A diverging
integration is caught in the step that produced it: nothing of it is published,
ERROR on /diagnostics, exit code 4.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Empty
from std_srvs.srv import SetBool, Trigger

from hopper_control.safety import FaultLog, SafetyParams, Watchdog, safe_command
from hopper_control.sensing import Sensed
from hopper_sim.model import conventions as cv
from hopper_sim.model import urdf
from hopper_sim.model.params import ParameterError, SimParams
from hopper_sim.physics.sim import COL, CommandError, SimulationDiverged, Simulator
from hopper_sim.ros import declare, diagnostics, markers, qos, spin, stats
from hopper_sim.ros.codec import decode, msg_class
from hopper_sim.ros.node_params import NODE_READ_ONLY, SimNodeParams, node_names
from hopper_sim.ros.sim_loop import CommandGate, Hold, Pacer
from hopper_sim.run import frames, wire
from hopper_sim.run.runner import initial_state
from hopper_sim.run.scenario import load, split_overrides
from hopper_sim.run.wire import sensed_from_row

CONTROLLER_INPUTS = (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT)


class _Stop(Exception):
    """The simulation cannot go on (it diverged): the node is finishing."""


READ_ONLY = NODE_READ_ONLY["sim"]


#: the sim's status until the first command (/diagnostics message), realtime / lockstep
WAITING = "waiting for a controller: the sim applies its safe command"
WAITING_LOCKSTEP = "waiting for a controller: the first state waits for its answer"


class SimNode(spin.HopperNode):
    def __init__(self):
        super().__init__("sim")
        self.np = declare.declare_group(self, SimNodeParams, read_only=READ_ONLY)
        groups = tuple(getattr(SimParams(), g) for g in SimParams.GROUPS)
        defaults = declare.group_defaults(*groups)
        safety_defaults = declare.group_defaults(SafetyParams())
        v = declare.declare(self, declare.group_specs(*groups, SafetyParams()))
        self.safety = SafetyParams.from_mapping({k.split(".", 1)[1]: v[k]
                                                 for k in safety_defaults})
        params = SimParams.from_ros_params({k: v[k] for k in defaults})
        initial, duration = {"rest": 1}, self.np.duration
        if self.np.scenario:
            sc = load(self.np.scenario)
            sim_o, _ = split_overrides(declare.scenario_overrides(self.np.scenario))
            params = params.with_overrides(sim_o)
            self.set_parameters([Parameter(k, value=x) for k, x in sim_o.items()])
            initial, duration = sc.initial, duration or sc.duration
        warm = Simulator(params)  # load the compiled kernels now, not on the first tick
        warm.step(0.0, None, push=(1.0, 0.0))
        warm.step_row(0.0, params.actuator.chi_min)
        self.sim = Simulator(params)
        self.initial = initial_state(self.sim, initial)
        self.sim.reset(self.initial)
        self.lockstep = self.np.mode == "lockstep"
        self._set_duration(duration)
        self.add_on_set_parameters_callback(self._on_params)
        # wire.STATE's publishing order: the controller's inputs first
        assert tuple(w.topic for w in wire.STATE[:3]) == CONTROLLER_INPUTS
        self.topics = [(w.topic, self.create_publisher(msg_class(w.msgtype), w.topic,
                                                       qos.SENSOR_QOS)) for w in wire.STATE]
        self.clock_pub = self.create_publisher(msg_class(wire.CLOCK.msgtype), cv.TOPIC_CLOCK,
                                               qos.CLOCK_QOS)
        self.held_pub = self.create_publisher(msg_class(wire.CLOCK.msgtype), cv.PRIVATE_HELD,
                                              qos.LATCHED_QOS)
        self.cmd_sub = self.subscribe(msg_class(wire.COMMAND.msgtype), cv.TOPIC_COMMAND,
                                      self._on_command, qos.COMMAND_IN_QOS)
        self.subscribe(WrenchStamped, cv.TOPIC_PUSH, self._on_push, qos.SETPOINT_QOS)
        # the recorder's ~/recorded: its first report (it has matched our writers) lets
        # the first state go, in either mode; lockstep then paces itself by the newest
        # state it has written
        self.pace = self.lockstep and bool(self.np.recorder)
        self.lead_ns = cv.t_to_ns(self.np.recorder_lead)
        #: None until the recorder's first ~/recorded
        self.recorded_ns: int | None = None
        self.behind_since = None
        if self.np.recorder:
            self.recorded_sub = self.subscribe(msg_class(wire.CLOCK.msgtype),
                                               cv.private(cv.PRIVATE_RECORDED,
                                                          self.np.recorder),
                                               self._on_recorded, qos.LATCHED_QOS)
        # lockstep: the controller's ~/ready (its readers have matched our writers) lets
        # the first state go: a state it has not matched would be lost, and the run with it
        self.controller_ready = not (self.lockstep and self.np.controller)
        if not self.controller_ready:
            self.controller_ready_sub = self.subscribe(
                Empty, cv.private(cv.PRIVATE_READY, self.np.controller),
                self._on_controller_ready, qos.LATCHED_QOS)
        self.serve(Trigger, cv.SRV_RESET, self._on_reset)
        self.serve(SetBool, cv.SRV_PAUSE, self._on_pause)
        self.markers = markers.Markers(self, self.sim) if self.np.publish_markers else None
        # loop state: k = states published; a computed state waits in self.row
        self.k, self.row, self.ready = 0, self.sim.record_row(), True
        self.drawing = _Frames(self)
        self.gate = CommandGate(self.sim.params.actuator)
        self.cmd = (0.0, self.initial.chi)
        self.last_emitted_ns = -1
        self.push, self.push_ticks, self.reset_requested = (0.0, 0.0), 0, False
        self.pacer, self.hold = Pacer(self.sim.dt), Hold(self.np.start_paused,
                                                          self.np.hold_at, self.sim.dt)
        self.started, self.last_emit, self.call_soon = False, None, False
        self.ready_since = None
        self.holding = False
        self.awaited_ns = None      # lockstep: stamp whose command we wait for
        self.last_progress = spin.monotonic()
        self.emit_wall = {}         # stamp -> wall time, for the round trip
        self.stats = {"period": stats.Hist(), "rtt": stats.Hist(), "late": stats.Hist(),
                      "stale": 0, "catchup": 0, "bad_commands": 0,
                      "safe_ticks": 0, "recorder_waits": 0}
        self.faults = diagnostics.Faults(self, self.safety.log_quiet)
        self.gaps = FaultLog(quiet=self.safety.log_quiet)  # watchdog trips: logged per burst
        # realtime: no command for safety.command_timeout -> the sim's own safe command
        self.commands_wd = Watchdog(self.safety.command_timeout)
        self.error: str | None = None               # the reason the simulation stopped
        self.sensed = Sensed()
        self.diag = diagnostics.Diagnostics(self, self.safety.diag_period,
                                            self._diag_values, self._status,
                                            lambda: cv.t_to_ns(self.row[COL.t]))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        spin.set_rt_priority(self, self.np.rt_priority)
        self.create_timer(0.005 if self.lockstep else 0.1, self._watchdog, clock=steady)

    def _set_duration(self, duration: float) -> None:
        rate = self.sim.params.integrator.rate_hz
        self.n_total = round(duration * rate) if duration > 0 else None

    # --- parameters --------------------------------------------------------------
    def _on_params(self, params):
        frozen = self.refuse_frozen(params)
        if not frozen.successful:
            return frozen
        sim_o = {p.name: p.value for p in params if p.name.split(".")[0] in SimParams.GROUPS}
        safety_o = {p.name.split(".", 1)[1]: p.value for p in params
                    if p.name.startswith("safety.")}
        try:
            node_p = self.np.replace(**declare.changes(SimNodeParams, params))
            new = self.sim.params.with_overrides(sim_o) if sim_o else None
            if new is not None:
                urdf.check_drawable(new)   # before anything is applied
            safety = self.safety.replace(**safety_o)
        except (ParameterError, TypeError, ValueError) as exc:
            self.faults("parameter refused", str(exc))
            return declare.result(False, str(exc))
        self.safety = safety
        diagnostics.apply_safety(self, safety)
        self.commands_wd.timeout = safety.command_timeout
        if new is not None:
            self.sim.set_params(new)
            self.gate.actuator = new.actuator
            self.drawing.describe(new)
        if node_p.hold_at != self.np.hold_at:
            self.hold.hold_at = node_p.hold_at
            self.call_soon = True
        if node_p.duration != self.np.duration:
            self._set_duration(node_p.duration)
        self.np = node_p
        return declare.result()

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
        verdict = self.gate.offer(ns, tau, chi, self.last_emitted_ns, self.lockstep)
        if not verdict.apply:
            if verdict.fault is not None:
                self._refuse(verdict.fault, verdict.detail)
            return
        now = spin.monotonic()
        ns = verdict.ns
        self.cmd = (verdict.tau, verdict.chi)
        if self.awaited_ns is not None and ns == self.awaited_ns:
            # lockstep: the next state first, as the controller waits for it; the
            # bookkeeping below is off that critical path
            self.awaited_ns = None
            self.last_progress = now
            if self.n_total is not None and self.k >= self.n_total:
                self._done()
            else:
                try:
                    self._compute()
                except _Stop:
                    return
                self._try_emit()
        if verdict.fault is not None:
            self.faults(verdict.fault, verdict.detail)
        first = self.commands_wd.last is None
        if self.commands_wd.feed(now) or first:
            self.diag.update()
        if first:
            self.get_logger().info("first command: a controller answers")
        sent = self.emit_wall.pop(ns, None)
        if sent is not None:
            self.stats["rtt"].add(now - sent)

    def _on_controller_ready(self, _data: bytes) -> None:
        if not self.controller_ready:
            self.controller_ready = True
            self.get_logger().info(f"the controller {self.np.controller!r} is ready")

    def _on_recorded(self, data: bytes) -> None:
        if not self.pace and self.recorded_ns is not None:
            return     # realtime: only the first report matters (the recorder is ready)
        ns = wire.parse_clock(data)
        if ns is None:
            return self._refuse("recorded unreadable", f"{cv.PRIVATE_RECORDED} is not a Clock")
        if self.recorded_ns is not None and ns <= self.recorded_ns:
            return
        self.recorded_ns = ns
        if self.behind_since is not None:
            # lockstep_timeout counts from the recorder's last progress
            self.behind_since = self.last_progress = spin.monotonic()
            if self.ready and self.awaited_ns is None:
                self._try_emit()

    def _ahead(self) -> bool:
        """Lockstep with a ``recorder`` (which has said it is ready: the run starts only
        then): the next state would be more than recorder_lead ahead of the newest it has
        written (the sim waits, and counts the waits)."""
        if wire.row_stamp_ns(self.row) - self.recorded_ns <= self.lead_ns:
            self.behind_since = None
            return False
        if self.behind_since is None:
            self.behind_since = spin.monotonic()
            self.stats["recorder_waits"] += 1
        return True

    def _on_push(self, data: bytes) -> None:
        m = decode(data, "geometry_msgs/msg/WrenchStamped")
        if m is None:
            return self.faults("push unreadable", "/hopper/push is not a WrenchStamped")
        f = m.wrench.force
        if not spin.finite(f.x, f.z):
            return self.faults("push non-finite", f"force ({f.x}, {f.z}) N")
        size, limit = math.hypot(f.x, f.z), self.np.push_force_max
        scale = 1.0
        if size > limit:
            self.faults("push clamped", f"|force| {size:g} N beyond push_force_max {limit:g} N")
            scale = limit / size
        self.push = (f.x * scale, f.z * scale)
        self.push_ticks = max(1, round(self.np.push_duration / self.sim.dt))

    def _on_reset(self, _req, resp):
        self.reset_requested = True
        resp.success, resp.message = True, "reset at the next tick"
        return resp

    def _on_pause(self, req, resp):
        if req.data:
            self.hold.paused = True
        else:
            self.hold.release(self.row[COL.t])
            if self.hold.hold_at != self.np.hold_at:   # keep the parameter in step
                self.np = self.np.replace(hold_at=self.hold.hold_at)
                self.set_parameters([Parameter("hold_at", value=self.hold.hold_at)])
        resp.success = True
        resp.message = f"{'paused' if self.hold.paused else 'running'} at t = {self.sim.t:.3f} s"
        if not self.hold.paused:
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
                self.row = sim.record_row()
            elif self.push_ticks:
                self.push_ticks -= 1
                sim.step(self.cmd[0], self.cmd[1], push=self.push)
                self.row = sim.record_row()
            else:
                self.row = sim.step_row(self.cmd[0], self.cmd[1])
        except SimulationDiverged as exc:
            self.error = f"simulation diverged at t = {exc.t:.6f} s: {exc.reason}"
            self.diag.update()     # ERROR at once; the bad state is never published
            self.finish(4, str(exc))
            raise _Stop from exc
        self.ready = True

    def _try_emit(self) -> bool:
        if self.hold.holds(self.row[COL.t]):
            if not self.holding:
                self.holding = True
                self.held_pub.publish(self._publish_clock())   # the same Clock message
            self.behind_since = None     # a hold is not the recorder's silence
            return False
        if self.pace and self._ahead():     # never in realtime: one test per tick
            return False
        self._emit()
        return True

    def _publish_clock(self) -> bytes:
        payload = wire.clock_payload(wire.row_stamp_ns(self.row))
        self.clock_pub.publish(payload)
        return payload

    def _command_silence(self) -> float | str:
        """While tripped: the silence [s] the command watchdog saw when it tripped."""
        silence = self.commands_wd.silence
        return "" if silence is None else round(silence, 6)

    def _emit(self) -> None:
        row = self.row
        now = spin.monotonic()
        # each message packed just before it goes: the controller's three inputs first
        for (_, pub), data in zip(self.topics, wire.iter_state_payloads(row)):
            pub.publish(data)
        ns = wire.row_stamp_ns(row)
        self.clock_pub.publish(wire.clock_payload(ns))
        self.last_emitted_ns = ns
        self.emit_wall[ns] = now
        if len(self.emit_wall) > 64:
            self.emit_wall.pop(next(iter(self.emit_wall)))
        if self.markers is not None:
            self.markers.update(row, self.k)
        self.drawing.update(row, ns)
        self.k += 1
        self.ready = False
        self.holding = False
        if self.lockstep:
            self.awaited_ns = ns
        # realtime: the tick period; lockstep: the wall time of a step (its median
        # against the DDS floor's: hopper bench --ros)
        if self.last_emit is not None:
            self.stats["period"].add(now - self.last_emit)
        self.last_emit = now

    def _unsubscribed(self) -> list[str]:
        """The topics still short of their subscribers (wait_for_subscribers: the sensor
        topics all of them, the rest all but the controller)."""
        n = self.np.wait_for_subscribers
        n = (1 if self.lockstep else 0) if n < 0 else n
        names = node_names(self.np.subscriber_nodes)
        return [pub.topic_name for i, (_, pub) in enumerate(self.topics)
                if not spin.subscribed(self, pub, n if i < 3 else n - 1, names)]

    def _start_ready(self) -> bool:
        return not self._unsubscribed() and self._recorder_ready() and \
            self.controller_ready and \
            (not self.lockstep or self.cmd_sub.get_publisher_count() > 0)

    def _recorder_ready(self) -> bool:
        """No ``recorder``, or it has said it is ready: its side of the match with our
        writers is made, so it gets the first state (a handshake, not start_delay's
        grace, in realtime too)."""
        return not self.np.recorder or self.recorded_ns is not None

    def _start(self) -> None:
        self.started = True
        self.wall0 = spin.monotonic()
        self.pacer.restart(self.wall0, 0)
        # the watchdog starts with the first command: until then the sim is "waiting for
        # a controller" (and applies its safe command), not "losing" one that never came
        self.last_emit = None
        self.last_progress = self.wall0
        self.get_logger().info(f"started ({self.np.mode}, "
                               f"{'forever' if self.n_total is None else self.n_total} ticks)")
        if self.lockstep:
            self._try_emit()

    def _resume(self) -> None:
        self.last_progress = spin.monotonic()
        if not self.started:
            return
        if not self.lockstep:
            self.pacer.restart(spin.monotonic(), self.k)   # the wall clock restarts here
            self.last_emit = None
            wd = self.commands_wd
            if not wd.tripped and wd.last is not None:   # a pause is not a lost controller
                wd.feed(self.pacer.deadline(self.k))
        elif self.ready and self.awaited_ns is None:
            self._try_emit()

    def _realtime_tick(self) -> None:
        if not self.started or self.exit_code is not None:
            return
        if self.holding and not self.hold.holds(self.row[COL.t]):
            self._resume()  # hold_at moved on
        now = spin.monotonic()
        due, burst = self.pacer.due(now), 0
        while self.k < due and burst < Pacer.BURST:
            if self.n_total is not None and self.k >= self.n_total:
                return self._done()
            if not self.ready:
                if self._commands_lost(now):
                    a = self.sim.params.actuator
                    self.cmd = safe_command(sensed_from_row(self.row, self.sensed),
                                            self.safety, a.chi_min, a.tau_max)
                    self.stats["safe_ticks"] += 1
                elif self.gate.applied_ns != cv.t_to_ns(self.row[COL.t]):
                    self.stats["stale"] += 1
                try:
                    self._compute()
                except _Stop:
                    return
            if not self._try_emit():
                return
            self.stats["late"].add(self.pacer.lateness(now, self.k - 1))
            burst += 1
        if burst > 1:
            self.stats["catchup"] += burst - 1

    def _commands_lost(self, now: float) -> bool:
        """Realtime command watchdog: no accepted command for safety.command_timeout."""
        wd = self.commands_wd
        if wd.tripped or wd.last is None:   # lost, or none yet (waiting for a controller)
            return True
        last = wd.last
        if wd.check(now):
            self.diag.update()   # the report first: a log call can be slow (rosout, file)
            line = self.gaps.record("command watchdog", now)
            if line is not None:
                self.get_logger().warning(f"no command for {1e3 * (now - last):.1f} ms: the sim "
                                          f"applies its safe command [{line}]")
            return True
        return False

    def _status(self) -> tuple[int, str]:
        if self.error is not None:
            return diagnostics.Diagnostics.ERROR, self.error
        if self.commands_wd.tripped:
            return diagnostics.Diagnostics.WARN, "no command: the sim applies its safe command"
        if self.started and self.exit_code is None and self.commands_wd.last is None:
            return diagnostics.Diagnostics.OK, WAITING_LOCKSTEP if self.lockstep else WAITING
        if self.started and self.exit_code is None and self.hold.holds(self.row[COL.t]):
            return diagnostics.Diagnostics.OK, "paused"
        if self.exit_code is None and (self.behind_since is not None or
                                       not (self.started or self._recorder_ready())):
            return diagnostics.Diagnostics.OK, f"waiting for the recorder {self.np.recorder!r}"
        return diagnostics.Diagnostics.OK, "ok" if self.exit_code is None else "finished"

    def _diag_values(self) -> dict:
        s = self.stats
        return {"mode": self.np.mode, "states": self.k, "sim_time": round(self.row[COL.t], 6),
                "bad_commands": s["bad_commands"], "command_timeouts": self.commands_wd.trips,
                "command_silence": self._command_silence(),
                "safe_ticks": s["safe_ticks"], "stale_commands": s["stale"],
                "catchup_ticks": s["catchup"], "recorder_waits": s["recorder_waits"],
                **self.boundary_values()}

    def deadline(self) -> float | None:
        """Realtime: when the next state is due (spin.run sleeps until then)."""
        if self.lockstep or not self.started or self.hold.paused or self.exit_code is not None:
            return None
        if self.holding:
            return spin.monotonic() + 0.002  # look again soon: hold_at may have moved on
        return self.pacer.deadline(self.k)

    def on_deadline(self) -> None:
        self._realtime_tick()

    def _watchdog(self) -> None:
        if self.exit_code is not None:
            return
        now = spin.monotonic()
        if not self.started:
            if not self._start_ready():
                self.ready_since = None
            elif self.ready_since is None:
                self.ready_since = now
            elif not self.hold.paused and now - self.ready_since >= self.np.start_delay:
                self._start()
            if not self.started and not self.hold.paused and \
                    now - self.last_progress > self.np.discovery_timeout:
                self._not_started()
            return
        if self.call_soon:
            self.call_soon = False
            if self.lockstep and self.ready and self.awaited_ns is None:
                self._try_emit()
        if self.holding:
            self._publish_clock()  # so that a late /clock subscriber sees the hold
            self.last_progress = now
        elif self.behind_since is not None and now - self.behind_since > self.np.lockstep_timeout:
            self.error = (f"lockstep: the recorder {self.np.recorder!r} wrote no state past "
                          f"t = {self.recorded_ns / 1e9:.3f} s (on "
                          f"{self.recorded_sub.topic_name}) within "
                          f"lockstep_timeout = {self.np.lockstep_timeout} s; the next state "
                          f"is due at {wire.row_stamp_ns(self.row) / 1e9:.3f} s, "
                          f"recorder_lead {self.np.recorder_lead} s")
            self.diag.update()
            self.finish(3, self.error)
        elif self.lockstep and self.awaited_ns is not None and \
                now - self.last_progress > self.np.lockstep_timeout:
            self.error = (f"lockstep: no /hopper/command for the state at t = "
                          f"{self.awaited_ns / 1e9:.3f} s within lockstep_timeout = "
                          f"{self.np.lockstep_timeout} s")
            self.diag.update()
            self.finish(3, self.error)

    def _not_started(self) -> None:
        """discovery_timeout has passed before the first state: exit 3 naming what is
        missing (lockstep: the controller, or its word; either mode: the recorder's)."""
        short = self._unsubscribed()
        after = f"after discovery_timeout = {self.np.discovery_timeout} s"
        if self.lockstep and (short or self.cmd_sub.get_publisher_count() == 0):
            why = ("lockstep: no controller (no matched /hopper/command publisher, or too few "
                   "subscribers" + (f" on {', '.join(short)}" if short else "")
                   + (f" among {self.np.subscriber_nodes}"
                      if short and self.np.subscriber_nodes else "") + f") {after}")
        elif not self.controller_ready:
            why = (f"lockstep: the controller {self.np.controller!r} has not said it is ready "
                   f"(on {self.controller_ready_sub.topic_name}) {after}; no state was published")
        elif not self._recorder_ready():
            why = (f"{self.np.mode}: the recorder {self.np.recorder!r} has not said it is ready "
                   f"(on {self.recorded_sub.topic_name}) {after}; no state was published")
        else:
            return    # only start_delay is left
        self.error = why
        self.diag.update()
        self.finish(3, why)

    def _done(self) -> None:
        self.finish(0, f"done: {self.k} states, t = {self.row[COL.t]:.3f} s")

    def drain(self, executor) -> None:
        """Before exiting: every reliable reader has all samples (repairs included)."""
        # A lost peer never acks (until its lease ends): after a failure, wait less.
        spin.await_acks(self, [pub for _, pub in self.topics], 5.0 if not self.exit_code else 1.0)
        self.diag.publish()
        self.diag.flush()

    def finish(self, code: int = 0, message: str = "") -> None:
        if self.exit_code is None:
            self.wall_end = spin.monotonic()
        super().finish(code, message)

    def close(self) -> None:
        wall = getattr(self, "wall_end", spin.monotonic()) - getattr(self, "wall0",
                                                                      spin.monotonic())
        sim_s = self.k * self.sim.dt
        s = self.stats
        out = {"mode": self.np.mode, "states": self.k, "sim_s": sim_s, "wall_s": wall,
               "rtf": sim_s / wall if wall > 0 else 0.0, "period": s["period"].summary_ms(),
               "rtt": s["rtt"].summary_ms(), "late": s["late"].summary_ms(),
               "stale_commands": s["stale"], "catchup_ticks": s["catchup"],
               "bad_commands": s["bad_commands"], "command_timeouts": self.commands_wd.trips,
                "command_silence": self._command_silence(),
               "safe_ticks": s["safe_ticks"], "recorder_waits": s["recorder_waits"],
               "faults": dict(self.faults.counts),
               "error": self.error, "exit_code": self.exit_code}
        try:
            stats.write_json(self.np.stats_file, out)
        except OSError as exc:
            self.get_logger().error(f"stats_file {self.np.stats_file!r}: {exc}")
        self.get_logger().info(f"{self.k} states in {wall:.2f} s wall ({out['rtf']:.2f}x), "
                               f"round trip p50 {out['rtt']['p50_ms']:.3f} ms")


class _Frames:
    """/robot_description always; /tf_static and /tf where tf2_msgs imports (module doc)."""

    def __init__(self, node: SimNode) -> None:
        from std_msgs.msg import String
        self.node = node
        self.desc_pub = node.create_publisher(String, cv.TOPIC_ROBOT_DESCRIPTION,
                                              qos.LATCHED_QOS)
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            TFMessage = None
        self.tf_pub = self.static_pub = None
        if TFMessage is not None:
            self.tf_pub = node.create_publisher(TFMessage, cv.TOPIC_TF, qos.TF_QOS)
            self.static_pub = node.create_publisher(TFMessage, cv.TOPIC_TF_STATIC,
                                                    qos.LATCHED_QOS)
        self.due = frames.Decimator()
        self.describe(node.sim.params)

    def describe(self, params: SimParams) -> None:
        self.frames = frames.Frames(urdf.joints(params))
        self.desc_pub.publish(wire.robot_description_payload(urdf.robot_urdf(params)))
        if self.static_pub is not None:
            sec, nsec = divmod(wire.row_stamp_ns(self.node.row), cv.NS)
            self.static_pub.publish(frames.pack(wire.TF_STATIC,
                                                self.frames.tf_static(sec, nsec)))

    def update(self, row, ns: int) -> None:
        if self.tf_pub is None or not self.due.due(ns):
            return
        r = row.tolist() if hasattr(row, "tolist") else row
        js = dict(zip(wire.JOINT_STATES.values, wire.JOINT_STATES.values_from_row(r)))
        odom = dict(zip(wire.ODOM.values, wire.ODOM.values_from_row(r)))
        sec, nsec = divmod(ns, cv.NS)
        self.tf_pub.publish(frames.pack(wire.TF, self.frames.tf(sec, nsec, js, odom)))


def main(argv: list[str] | None = None) -> int:
    def make() -> SimNode:
        try:
            return SimNode()
        except (SimulationDiverged, CommandError) as exc:
            raise ValueError(str(exc)) from exc
    return spin.run(make, argv, __doc__, "sim")


if __name__ == "__main__":
    import sys
    sys.exit(main())
