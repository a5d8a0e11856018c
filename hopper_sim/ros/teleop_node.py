"""``teleop`` node: setpoints from the keyboard, or a scenario's schedule on sim time.

Keyboard mode (no ``scenario``): w/x speed +-0.1 m/s, e/c height +-0.05 m,
s or space: stop (speed 0), 1/2/3: control.method, q: quit.  Raw keys when
stdin is a TTY, else one command per line; read once every publisher has
``wait_for_subscribers`` subscriptions and ``settle`` has passed (keys pressed
before wait in the terminal).  Publishes cmd_vel (TwistStamped, stamp 0 = apply
now) and hopper/desired_height; the method goes through the controller's
set_parameters service.  All names are relative: ``-r __ns:=/a`` steers the
hopper of namespace /a (its ``sim`` and ``controller`` nodes).  One status line
(rewritten in place on a TTY, logged on change otherwise): the speed, height and
method (the controller's own once it answers, then what the keys ask) and whether
a controller listens (a warning when none does); an unknown key says so.

Script mode (``scenario``): plays the schedule on /clock.  speed and position
go on /cmd_vel and /hopper/desired_position stamped with their due time,
published ``lead`` seconds ahead (the controller holds them until due); height
(std_msgs/Float64 has no stamp) goes on /hopper/desired_height at its due time;
``set`` entries go to the controller's set_parameters (control.*, model.*,
actuator.*) and the sim's (model.*, actuator.*, integrator.*).  ``sync:=true``
(lockstep): before each action the sim is held (its ``hold_at``), so every
setpoint and parameter lands on the tick the headless runner applies it at
(height then also goes through control.height).  Sync waits on the sim's
latched ``sim/held`` (one message per hold) instead of /clock, and holds the sim
at its last state too: released there, it exits once the sim has finished.
``start_sim``: unpause the sim once every publisher has ``wait_for_subscribers``
matched subscriptions and ``settle`` seconds have passed (discovery completes
each link's other direction).
Exits 0 when sim time reaches the scenario's duration.
"""
from __future__ import annotations

import os
import select
import sys
from dataclasses import dataclass, replace

from geometry_msgs.msg import PointStamped, TwistStamped
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from hopper_control.params import ControllerParams
from hopper_sim.model import conventions as cv
from hopper_sim.ros import declare, qos, spin
from hopper_sim.ros.codec import msg_class
from hopper_sim.ros.node_params import NODE_READ_ONLY, TeleopNodeParams, node_names
from hopper_sim.run import wire
from hopper_sim.run.scenario import load
from hopper_sim.run.schedule import is_due

STAMPED = {"control.speed": "speed", "control.position": "position"}
SIM_GROUPS = ("model", "actuator", "integrator")
CTL_GROUPS = ("control", "model", "actuator")


class TeleopNode(spin.HopperNode):
    def __init__(self):
        super().__init__("teleop")
        v = self.p = declare.declare_group(self, TeleopNodeParams,
                                           read_only=NODE_READ_ONLY["teleop"])
        self.pub = {"speed": self.create_publisher(TwistStamped, cv.TOPIC_CMD_VEL, qos.SETPOINT_QOS),
                    "height": self.create_publisher(Float64, cv.TOPIC_DESIRED_HEIGHT,
                                                    qos.SETPOINT_QOS),
                    "position": self.create_publisher(PointStamped, cv.TOPIC_DESIRED_POSITION,
                                                      qos.SETPOINT_QOS)}
        # relative: the sim and controller of this node's namespace
        self.ctl_cli = self.create_client(SetParameters, f"{v.controller_node}/set_parameters")
        self.sim_cli = self.create_client(SetParameters, f"{v.sim_node}/set_parameters")
        self.pause_cli = self.create_client(SetBool, cv.private(cv.SRV_PAUSE, v.sim_node))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if not v.scenario:
            # keys are read once every publisher has its subscribers (and settle has
            # passed): a key pressed before waits in the terminal, not lost on the wire
            self.keys = Keyboard(self)
            self.ready_since = None
            self.keys_timer = self.create_timer(0.05, self._keys_ready, clock=steady)
            self.get_logger().info(
                f"waiting for {int(v.wait_for_subscribers)} subscriber(s) of "
                f"{', '.join(p.topic_name for p in self.pub.values())} (the controller; "
                "Ctrl-C quits)")
            return
        sc = load(str(v.scenario))
        self.sc, self.duration = sc, float(v.duration) or sc.duration
        self.actions = []  # (gate time, kind, changes): 'pub' stamped ahead, 'now' at due time
        for e in sc.schedule:
            ahead = {k: x for k, x in e.changes.items() if k in STAMPED}
            rest = {k: x for k, x in e.changes.items() if k not in STAMPED}
            if ahead:
                self.actions.append((e.t - float(v.lead), "pub", e.t, ahead))
            if rest:
                self.actions.append((e.t, "now", e.t, rest))
        self.actions.sort(key=lambda a: a[0])
        self.now_ns, self.dt, self.busy, self.started = -1, 1e-3, False, False
        self.dt_seen = None
        self.pending: float | None = None   # sync: a hold that arrived while busy
        if v.sync:
            # Sync acts only where the sim holds, so it waits on the sim's latched hold
            # notices, once per hold, not on 1 kHz /clock, whose deliveries cost each
            # lockstep step ~0.1-0.2 ms of the two cores here (README, lockstep).  The
            # tick is then the scenario's, as the sim runs it.
            self.dt, self.dt_seen = sc.sim.integrator.dt, True
            self.clock_sub = self.subscribe(msg_class(wire.CLOCK.msgtype),
                                            cv.private(cv.PRIVATE_HELD, v.sim_node),
                                            self._on_clock, qos.LATCHED_QOS)
        else:
            self.clock_sub = self.subscribe(msg_class(wire.CLOCK.msgtype), cv.TOPIC_CLOCK,
                                            self._on_clock, qos.CONTROL_IN_QOS)
        self.ready_since = None
        self.startup = self.create_timer(0.02, self._startup, clock=steady)
        spin.set_rt_priority(self, int(v.rt_priority))

    def _subscribed(self) -> bool:
        n, names = int(self.p.wait_for_subscribers), node_names(self.p.subscriber_nodes)
        return all(spin.subscribed(self, p, n, names) for p in self.pub.values())

    # --- keyboard mode -----------------------------------------------------------
    def _keys_ready(self) -> None:
        if not self._subscribed():
            self.ready_since = None
            return
        self.ready_since = self.ready_since or spin.monotonic()
        if spin.monotonic() - self.ready_since < self.p.settle:
            return
        self.keys_timer.cancel()
        self.get_logger().info(f"connected: {Keyboard.HELP}")
        self.create_timer(0.05, self.keys.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    # --- script mode -------------------------------------------------------------
    def _startup(self) -> None:
        if not self._subscribed():
            return
        if (self.p.start_sim or self.p.sync) and self.clock_sub.get_publisher_count() < 1:
            return
        clis = [self.ctl_cli] + ([self.sim_cli, self.pause_cli] if self.p.start_sim or
                                 self.p.sync else [])
        if not all(cl.service_is_ready() for cl in clis):
            return
        # each link is matched in both directions separately; a reader drops what
        # arrives before it has matched the writer: give discovery a moment
        self.ready_since = self.ready_since or spin.monotonic()
        if spin.monotonic() - self.ready_since < self.p.settle:
            return
        self.startup.cancel()
        ctl = self.sc.control
        for kind in ("speed", "height", "position"):   # the initial setpoints, "now"
            self._publish(kind, getattr(ctl, kind), 0)
        self.get_logger().info(f"playing {self.sc.name}: {len(self.actions)} actions, "
                               f"{self.duration:g} s")
        self._run_due(0.0, then=self._go)

    def _go(self) -> None:
        self.started = True
        if self.p.start_sim:
            self.pause_cli.call_async(SetBool.Request(data=False))

    def _on_clock(self, data: bytes) -> None:
        ns = wire.parse_clock(data)
        if ns is None:
            return
        if self.now_ns >= 0 and ns > self.now_ns:  # the tick: smallest clock step seen
            step = (ns - self.now_ns) / 1e9
            self.dt = step if self.dt_seen is None else min(self.dt, step)
            self.dt_seen = True
        self.now_ns = max(ns, self.now_ns)
        self._on_time(self.now_ns / 1e9)

    def _on_time(self, t: float) -> None:
        if self.busy or not self.started:
            if self.p.sync:   # each hold is told once: act on it once the calls are done
                self.pending = t
            return
        if t >= self.duration - 1.5 * self.dt:
            done = f"scenario {self.sc.name} done at t = {t:.3f} s"
            if not self.p.sync:
                return self.finish(0, done)
            # held at the last state: let it go; done once the sim has gone (it ends
            # the run on its own, and a launch ends with us: not before its last state)
            self.busy = True
            self._call(self.sim_cli, [Parameter("hold_at", value=0.0)],
                       lambda: self._finish_after_sim(done))
        else:
            self._run_due(t)

    def _run_due(self, t: float, then=None) -> None:
        """Do the actions due at tick ``t`` (schedule.is_due); in sync mode hold the sim at
        the next one."""
        due = []
        while self.actions and is_due(t, self.actions[0][0], self.dt):
            due.append(self.actions.pop(0))
        if not due and then is None:
            return
        ctl_p, sim_p = [], []
        for _, kind, t_due, changes in due:
            if kind == "pub":
                for key, x in changes.items():
                    self._publish(STAMPED[key], x, cv.t_to_ns(t_due))
                continue
            for key, x in changes.items():
                group = key.split(".")[0]
                if key == "control.height":
                    self._publish("height", x, 0)
                    if not self.p.sync:
                        continue
                if group in CTL_GROUPS:
                    ctl_p.append(Parameter(key, value=x))
                if group in SIM_GROUPS:
                    sim_p.append(Parameter(key, value=x))
        if self.p.sync:
            # the next action, or the last state (its hold tells us the run is done)
            nxt = self.actions[0][0] if self.actions else self.duration - self.dt
            hold = 0.0 if is_due(0.0, nxt, self.dt) else float(nxt)   # due now: no hold
            sim_p.append(Parameter("hold_at", value=hold))
        self.busy = True
        self._call(self.ctl_cli, ctl_p, lambda: self._call(self.sim_cli, sim_p, lambda: (
            then and then(), self._idle())))

    def _finish_after_sim(self, message: str) -> None:
        def check() -> None:
            if self.clock_sub.get_publisher_count() == 0:
                self.finish(0, message)
        self.create_timer(0.02, check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _idle(self) -> None:
        self.busy = False
        if self.pending is not None:
            t, self.pending = self.pending, None
            self._on_time(t)

    def _call(self, client, params, done) -> None:
        if not params:
            return done()
        req = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
        fut = client.call_async(req)

        def finished(f) -> None:
            res = f.result()
            for p, r in zip(params, res.results if res else []):
                if not r.successful:
                    return self.finish(4, f"{client.srv_name}: {p.name} = {p.value} refused: "
                                          f"{r.reason}")
            done()
        fut.add_done_callback(finished)

    def _publish(self, kind: str, value: float, stamp_ns: int) -> None:
        sec, nsec = cv.split_ns(stamp_ns)
        if kind == "height":
            msg = Float64(data=float(value))
        elif kind == "speed":
            msg = TwistStamped()
            msg.header.frame_id = cv.FRAME_BASE
            msg.twist.linear.x = float(value)
        else:
            msg = PointStamped()
            msg.header.frame_id = cv.FRAME_ODOM
            msg.point.x = float(value)
        if kind != "height":
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        self.pub[kind].publish(msg)


#: the controller's methods (Sec. III; ControllerParams.method)
METHODS = {1: "foot placement", 2: "leg sweeping", 3: "servo attitude"}
SPEED_STEP, HEIGHT_STEP = 0.1, 0.05   #: m/s, m per key press


@dataclass(frozen=True)
class KeyState:
    """What the keyboard has asked for, and what it knows of the controller."""

    speed: float
    height: float
    method: int
    controller: bool = False      #: a controller subscribes to the setpoints
    note: str = ""                #: the last key's news (a refusal, an unknown key)


def on_key(st: KeyState, ch: str) -> tuple[KeyState, str | None]:
    """(new state, action) of one key; action: "speed", "height", "method", "quit" or None.

    Pure: the node publishes what the action names.  An unknown key says so in ``note``.
    """
    if ch in "wxs ":
        speed = {"w": st.speed + SPEED_STEP, "x": st.speed - SPEED_STEP}.get(ch, 0.0)
        return replace(st, speed=round(speed, 3), note=""), "speed"
    if ch in "ec":
        height = max(0.0, st.height + (HEIGHT_STEP if ch == "e" else -HEIGHT_STEP))
        return replace(st, height=round(height, 3), note=""), "height"
    if ch in "123":
        return replace(st, method=int(ch), note=""), "method"
    if ch == "q":
        return st, "quit"
    if ch in "\r\n":          # line mode: the Enter after each command
        return st, None
    return replace(st, note=f"unknown key {ch!r} ({Keyboard.HELP})"), None


#: the controller's parameters the status line shows, and KeyState's field of each
SHOWN = {"control.speed": "speed", "control.height": "height", "control.method": "method"}


def from_controller(st: KeyState, values: dict[str, float | int]) -> KeyState:
    """The status with the controller's own values (GetParameters), where it gave them."""
    got = {SHOWN[k]: v for k, v in values.items() if k in SHOWN}
    if "method" in got:
        got["method"] = int(got["method"])
    return replace(st, **got)


def status_line(st: KeyState) -> str:
    """One line: the setpoints asked for, the method, whether a controller listens."""
    ctl = "controller listening" if st.controller else \
        "NO CONTROLLER listening (start one: hopper controller)"
    line = (f"speed {st.speed:+.2f} m/s | height {st.height:.2f} m | method {st.method} "
            f"({METHODS.get(st.method, '?')}) | {ctl}")
    return f"{line} | {st.note}" if st.note else line


class Keyboard:
    """Keyboard teleop: keys -> setpoints (see the module doc), one status line."""

    HELP = "w/x speed +-0.1, e/c height +-0.05, s/space stop, 1/2/3 method, q quit"

    def __init__(self, node: TeleopNode):
        self.node = node
        d = ControllerParams()
        self.st = KeyState(d.speed, d.height, d.method)
        self.fd = sys.stdin.fileno()
        self.tty = os.isatty(self.fd)
        self.saved = None
        self.shown = ""
        if self.tty:
            import termios
            import tty
            self.saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
        # beside the controller's set_parameters, whatever its name: its current values
        base = node.ctl_cli.srv_name.rsplit("/", 1)[0]
        self.get_cli = node.create_client(GetParameters, f"{base}/get_parameters")
        self.actions, self.refresh = 0, False   # keys acted on; ask the controller again
        node.get_logger().info(self.HELP)
        node.close = self.restore  # type: ignore[method-assign]

    def restore(self) -> None:
        if self.saved is not None:
            import termios
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)
            print(file=sys.stderr)   # leave the status line

    def listening(self) -> bool:
        """A controller takes our setpoints: /cmd_vel has a subscriber and the
        controller's parameter service (the method) answers."""
        n = self.node
        return n.pub["speed"].get_subscription_count() > 0 and n.ctl_cli.service_is_ready()

    def show(self) -> None:
        line = status_line(self.st)
        if line == self.shown:
            return
        if not self.st.controller and (not self.shown or "NO CONTROLLER" not in self.shown):
            self.node.get_logger().warning("no controller listens on the setpoint topics "
                                           "(start one: hopper controller)")
        self.shown = line
        if self.tty:
            sys.stderr.write("\r\x1b[K" + line)
            sys.stderr.flush()
        else:
            self.node.get_logger().info(line)

    def poll(self) -> None:
        listening = self.listening()
        if listening and (self.refresh or not self.st.controller) and \
                self.get_cli.service_is_ready():
            # a controller (again): show its values, not what this keyboard last asked
            self.refresh = False
            asked_at = self.actions
            self.get_cli.call_async(GetParameters.Request(names=list(SHOWN))) \
                .add_done_callback(lambda fut: self._current(fut, asked_at))
        self.st = replace(self.st, controller=listening)
        while select.select([self.fd], [], [], 0)[0]:
            data = os.read(self.fd, 64).decode(errors="ignore")
            if not data:
                return self.node.finish(0, "stdin closed")
            for ch in data:
                self.key(ch)
        self.show()

    def key(self, ch: str) -> None:
        n = self.node
        before = self.st.method
        self.st, action = on_key(self.st, ch)
        self.actions += action is not None
        if action == "quit":
            return n.finish(0, "quit")
        if action in ("speed", "height"):
            n._publish(action, getattr(self.st, action), 0)
        elif action == "method":
            req = SetParameters.Request(parameters=[Parameter(
                "control.method", value=self.st.method).to_parameter_msg()])
            if not n.ctl_cli.service_is_ready():
                self.st = replace(self.st, method=before,
                                  note="method not sent: no controller answers")
            else:
                n.ctl_cli.call_async(req).add_done_callback(
                    lambda fut: self._method_answer(fut, before))
        self.show()

    def _current(self, fut, asked_at: int) -> None:
        """The controller's current speed, height and method (GetParameters answer); one
        overtaken by a key pressed meanwhile is asked again."""
        if asked_at != self.actions:
            self.refresh = True
            return
        T = ParameterType
        try:
            got = fut.result().values
            values = {name: v.double_value if v.type == T.PARAMETER_DOUBLE else v.integer_value
                      for name, v in zip(SHOWN, got)
                      if v.type in (T.PARAMETER_DOUBLE, T.PARAMETER_INTEGER)}
        except Exception:   # a broken answer: keep what we show
            return
        self.st = from_controller(self.st, values)
        self.show()

    def _method_answer(self, fut, before: int) -> None:
        """The controller's answer to a method change: refused -> the old method stays."""
        try:
            r = fut.result().results[0]
        except Exception as exc:   # a broken answer: say so
            self.st = replace(self.st, method=before, note=f"method: no answer ({exc})")
        else:
            if not r.successful:
                self.st = replace(self.st, method=before, note=f"method refused: {r.reason}")
        self.show()


def main(argv: list[str] | None = None) -> int:
    return spin.run(TeleopNode, argv, __doc__, "teleop")


if __name__ == "__main__":
    sys.exit(main())
