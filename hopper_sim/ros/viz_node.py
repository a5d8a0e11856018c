"""``viz`` node (``hopper viz``): the running hopper to Foxglove, over its WebSocket protocol.

A small rclpy node beside ``hopper launch`` (or any suite on the domain): it
subscribes to the sim's /robot_description, /joint_states, /odom and
/hopper/contact, the controller's phase and the /cmd_vel setpoint, and serves
with the ``foxglove-sdk`` package (import ``foxglove``; the ``viz`` extra):

* /robot_description, /tf_static, /tf and /hopper/markers (body, leg, foot, CG
  print, ground) as ROS 2 messages (CDR, schema ``ros2msg``): the bags' own
  bytes (hopper_sim.run.frames; the same rule picks the drawn states, VIZ_RATE_HZ);
* /odom as received;
* conventions.FOXGLOVE_PLOT_CHANNEL, JSON: ``t`` [s], ``speed`` x2' [m/s],
  ``desired_speed`` [m/s], ``theta2`` [rad], ``phase`` (ControllerPhase), for
  Foxglove's plots (viz/hopper.foxglove.json: 3D view + speed vs desired speed,
  theta2, phase).

Log times are the states' sim-time stamps.  The protocol has no latching: the
model and the fixed frames are sent to each new subscriber and again every
``latch_period``.  Parameters: ``port`` (8765, Foxglove's default; a port in use is
a clear error, exit 2), ``host``, ``latch_period``.  The state subscriptions are best
effort (conventions.QOS_VIZ_IN): a viewer never holds up the loop.
"""
from __future__ import annotations

import threading

from hopper_sim.model import conventions as cv
from hopper_sim.model.params import ParameterError
from hopper_sim.ros import declare, qos, spin
from hopper_sim.ros.codec import msg_class
from hopper_sim.ros.node_params import NODE_READ_ONLY, VizNodeParams
from hopper_sim.run import frames, wire
from hopper_sim.run.wire import TYPESTORE

#: the plot channel's fields (JSON schema)
PLOT_FIELDS = {"t": "sim time [s]", "speed": "forward speed of the body CG x2' [m/s]",
               "desired_speed": "speed setpoint (/cmd_vel) [m/s]",
               "theta2": "body angle [rad]", "phase": "controller phase (ControllerPhase)"}


def _foxglove():
    try:
        import foxglove
    except ImportError as exc:
        raise ValueError("hopper viz needs the foxglove-sdk package "
                         "(pip install 'hopper_sim[viz]' or pip install foxglove-sdk)") from exc
    return foxglove


def ros2_schema(foxglove, msgtype: str):
    """A Foxglove schema of a ROS 2 message type (its .msg text, as rosbag2's MCAP has)."""
    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode())


class VizNode(spin.HopperNode):
    def __init__(self):
        super().__init__("viz")
        self.np = declare.declare_group(self, VizNodeParams, read_only=NODE_READ_ONLY["viz"])
        fg = _foxglove()
        self.lock = threading.Lock()   # the server's thread asks for the latched messages
        self.latched: dict[str, bytes] = {}
        topics = {**cv.VIZ_TOPIC_TYPES, cv.TOPIC_ODOM: cv.TOPIC_TYPES[cv.TOPIC_ODOM]}
        # channels named as the topics resolve here (/odom, /a/odom): Foxglove has no
        # namespaces, and its layout (viz/) names them absolute
        self.channels = {t: fg.Channel(self.resolve_topic_name(t), message_encoding="cdr",
                                       schema=ros2_schema(fg, k)) for t, k in topics.items()}
        self.by_channel = {self.resolve_topic_name(t): t for t in topics}
        self.plot = fg.Channel(cv.FOXGLOVE_PLOT_CHANNEL, schema={
            "type": "object", "title": "hopper plot values",
            "properties": {k: {"type": "number", "description": d}
                           for k, d in PLOT_FIELDS.items()}})
        node = self

        class Listener:
            def on_subscribe(self, client, channel) -> None:
                node._resend(node.by_channel.get(channel.topic, channel.topic))
        try:
            self.server = fg.start_server(name="hopper_sim", host=self.np.host,
                                          port=self.np.port, server_listener=Listener())
        except RuntimeError as exc:
            raise ParameterError(f"port {self.np.port} on {self.np.host}: cannot serve "
                                 f"({exc}); choose another with -p port:=N "
                                 "(hopper viz --port N)") from exc
        self.port = self.server.port
        self.frames: frames.Frames | None = None
        self.description: str | None = None
        self.joiner = frames.StateJoiner()
        self.desired_speed = 0.0
        self.phase = 0
        self.latest_js = 0
        self.drawn = 0
        from std_msgs.msg import String
        self.subscribe(String, cv.TOPIC_ROBOT_DESCRIPTION, self._on_description,
                       qos.LATCHED_QOS)
        for topic in frames.StateJoiner.PARTS:
            self.subscribe(msg_class(cv.TOPIC_TYPES[topic]), topic, self._on_state(topic),
                           qos.VIZ_IN_QOS)
        self.subscribe(msg_class(wire.CMD_VEL.msgtype), cv.TOPIC_CMD_VEL, self._on_cmd_vel,
                       qos.VIZ_IN_QOS)
        self.subscribe(msg_class(wire.CONTROLLER_PHASE.msgtype), cv.TOPIC_CONTROLLER_PHASE,
                       self._on_phase, qos.VIZ_IN_QOS)
        self.create_timer(self.np.latch_period, self._resend_all)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{self.np.host}:{self.port} "
                               "(Foxglove: Open connection -> Foxglove WebSocket)")

    # --- latched messages -----------------------------------------------------------
    def _resend(self, topic: str) -> None:
        with self.lock:
            data = self.latched.get(topic)
        if data is not None:
            self.channels[topic].log(data)

    def _resend_all(self) -> None:
        for topic in list(self.latched):
            self._resend(topic)

    def _on_description(self, data: bytes) -> None:
        text = wire.parse_robot_description(data)
        if text is None or text == self.description:
            return
        try:
            fr = frames.Frames.from_urdf(text)
        except ParameterError as exc:
            self.faults("robot_description refused", str(exc))
            return
        self.frames, self.description = fr, text
        sec, nsec = divmod(self.latest_js, cv.NS)
        with self.lock:
            self.latched[cv.TOPIC_ROBOT_DESCRIPTION] = wire.robot_description_payload(text)
            self.latched[cv.TOPIC_TF_STATIC] = frames.pack(wire.TF_STATIC,
                                                           fr.tf_static(sec, nsec))
        self._resend_all()

    # --- states -----------------------------------------------------------------------
    def _on_cmd_vel(self, data: bytes) -> None:
        v = wire.CMD_VEL.parse(data)
        if v is not None and spin.finite(v[-1]):
            self.desired_speed = v[-1]

    def _on_phase(self, data: bytes) -> None:
        v = wire.parse_phase(data)
        if v is not None:
            self.phase = v

    def _on_state(self, topic: str):
        stamped = topic != cv.TOPIC_CONTACT

        def cb(data: bytes) -> None:
            # /hopper/contact has no stamp: it belongs to the last /joint_states (the sim
            # publishes it right after), as the recorder logs it
            if topic == cv.TOPIC_JOINT_STATES:
                got = wire.parse_joint_states(data)
                if got is None:
                    return
                self.latest_js = got[0]
            if topic == cv.TOPIC_ODOM:
                got = wire.parse_odom(data)
                if got is None:
                    return
                self.channels[cv.TOPIC_ODOM].log(bytes(data), log_time=got[0])
            ns = (got[0] if stamped else self.latest_js)
            state = self.joiner.offer(topic, bytes(data), ns)
            if state is not None:
                self._draw(*state)
        return cb

    def _draw(self, ns: int, js: dict, odom: dict, contact: int, cg: tuple) -> None:
        s = wire.sensed_from_messages(tuple(js[n] for n in wire.JOINT_STATES.names),
                                      tuple(odom[n] for n in wire.ODOM.names), contact)
        self.plot.log({"t": ns / cv.NS, "speed": s.dx2, "desired_speed": self.desired_speed,
                       "theta2": s.theta2, "phase": self.phase}, log_time=ns)
        if self.frames is None:
            return
        sec, nsec = divmod(ns, cv.NS)
        self.channels[cv.TOPIC_TF].log(frames.pack(wire.TF, self.frames.tf(sec, nsec, js, odom)),
                                       log_time=ns)
        self.channels[cv.TOPIC_MARKERS].log(frames.pack(
            wire.MARKERS, self.frames.markers(sec, nsec, js, odom, contact, cg)), log_time=ns)
        self.drawn += 1

    def close(self) -> None:
        self.server.stop()
        self.get_logger().info(f"served {self.drawn} drawn states")


def main(argv: list[str] | None = None) -> int:
    return spin.run(VizNode, argv, __doc__, "viz")


if __name__ == "__main__":
    import sys
    sys.exit(main())
