"""Message, topic, frame and joint-name conventions: the one place they are defined.

Angles (paper -> ROS, REP 103)
------------------------------
The paper (Raibert & Brown 1984, Fig. 1) measures the leg angle ``theta1`` and the
body angle ``theta2`` from the vertical, positive when the top of the link leans
towards +x (forward).  ROS uses x forward, y left, z up; a positive rotation about
+y (pitch) turns +z towards +x.  Hence the paper's angles *are* ROS pitch angles:

* body pitch (``/odom`` orientation, rotation about y)  = ``theta2``
* leg pitch                                           = ``theta1``
* joint ``hip`` position                              = ``theta1 - theta2``
  (leg relative to body, about the body's y axis)

The paper's vertical axis ``y`` is ROS ``z``; the paper's ``x`` is ROS ``x``.
Hip effort (the one statement of it; README "Model and conventions")
--------------------------------------------------------------------
Joint ``hip`` has parent ``base_link`` (the body) and child the leg, axis +y; its
position is ``theta1 - theta2``.  Its effort on ``/joint_states`` and
``/hopper/command`` is the joint's own (REP 103, URDF, ros2_control): the torque on
the child link (the leg) about the joint axis.  The paper's hip torque ``tau``
(eq. 1, Appendix I, eqs. 36, 39) acts +tau on the body and -tau on the leg, so

    effort[hip] = HIP_EFFORT_SIGN * tau = -tau

and ``effort[hip] * velocity[hip] = -tau (theta1' - theta2')`` is the power the hip
puts into the system.  The cores (physics, controller, Run.tau, Run.cmd_tau) keep
the paper's ``tau``; hopper_sim.run.wire is the one place that converts.

Bags written before this convention (BAG_FORMAT 1) carry ``tau`` itself in the hip
effort; the analysis reads the format from the bag's metadata (BAG_FORMAT_KEY in
rosbag2's ``custom_data``, hopper_sim.run.wire.hip_effort_sign).
"""
from __future__ import annotations

from enum import IntEnum

# --- stamps -----------------------------------------------------------------
NS = 1_000_000_000   #: nanoseconds per second (builtin_interfaces/Time)


def t_to_ns(t: float) -> int:
    """Sim time [s] -> stamp in integer ns, rounded to nearest (k ms is exactly k * 10^6)."""
    return int(round(t * 1e9))


def split_ns(ns: int) -> tuple[int, int]:
    """Integer ns -> (sec, nanosec) of builtin_interfaces/Time."""
    return divmod(ns, NS)


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time (anything with sec, nanosec) -> integer ns."""
    return stamp.sec * NS + stamp.nanosec


# --- frames -----------------------------------------------------------------
FRAME_ODOM = "odom"          #: world frame fixed to the ground, origin at x=0 on the ground
FRAME_BASE = "base_link"     #: body centre of gravity, pitched by theta2
# The robot model's other links (hopper_sim.model.urdf): planar in x-z, rotations about y
FRAME_HIP = "hip_link"       #: at the hip, turning with the leg (pitch theta1); no mass
FRAME_LEG = "leg_link"       #: the leg below the spring (M1, I1), origin at its CG
FRAME_FOOT = "foot"          #: the foot point (x0, y0), fixed r1 below the leg CG
FRAME_ACTUATOR = "actuator_link"  #: the actuator's end, chi from the hip along the leg

# --- joints -----------------------------------------------------------------
JOINT_HIP = "hip"                    #: theta1 - theta2 [rad]; effort = -tau [N m] (doc)
JOINT_LEG = "leg"                    #: w, foot-to-hip distance [m]; effort = F_K [N]
JOINT_LEG_ACTUATOR = "leg_actuator"  #: chi, actuator length [m]
JOINT_NAMES = (JOINT_HIP, JOINT_LEG, JOINT_LEG_ACTUATOR)
#: joint ``hip``'s effort per unit of the paper's tau (module doc: torque on the leg)
HIP_EFFORT_SIGN = -1.0

# --- bag format -------------------------------------------------------------
#: rosbag2 metadata ``custom_data`` key of the hopper bag format
BAG_FORMAT_KEY = "hopper_sim.bag_format"
#: 1: hip effort = tau (the paper's sign; bags without BAG_FORMAT_KEY written by rosbags);
#: 2: hip effort = HIP_EFFORT_SIGN * tau, the joint's own convention
BAG_FORMAT = 2
#: hip effort per unit tau in each bag format
HIP_EFFORT_SIGN_OF_FORMAT = {1: 1.0, 2: HIP_EFFORT_SIGN}
JOINT_FOOT = "foot_joint"            #: fixed (leg_link -> foot): no state, not on /joint_states

# --- names -------------------------------------------------------------------
# Topic names are relative: a node resolves them in its namespace (``--ros-args -r
# __ns:=/a``, launch's PushRosNamespace / ``namespace``), so ``odom`` is ``/odom`` at
# the root and ``/a/odom`` in ``/a``; two hoppers in two namespaces share a domain.
# Node-private services are ``~/name`` (``/a/sim/pause``).  Global by ROS convention,
# and so absolute here: ``/diagnostics`` (diagnostic_aggregator listens there; each
# status names its node, namespace included) and ``/rosout``; ``/tf`` and
# ``/tf_static`` are global too.  ``clock`` is the one exception to the convention:
# every sim is its own time base, so each namespace has its own clock -- at the root
# it is ``/clock``, as ROS expects; in ``/a`` it is ``/a/clock``, and a use_sim_time
# node there needs ``-r /clock:=/a/clock`` (rclpy's time source subscribes to the
# absolute ``/clock``; ``hopper launch`` and the launch file give every node of a
# namespaced suite that remap).  One /clock shared by two sims would interleave two
# times.
#
# Bags store the resolved name (what ``ros2 bag record`` stores, and what ``ros2 bag
# play`` republishes): ``/odom`` from the root namespace and from ``hopper run
# --bag``, ``/a/odom`` from a recorder in ``/a``.  The analysis loader accepts
# either (:func:`relative`).

# --- topics (sensed) --------------------------------------------------------
TOPIC_JOINT_STATES = "joint_states"
TOPIC_ODOM = "odom"
TOPIC_CONTACT = "hopper/contact"
TOPIC_FOOT = "hopper/foot"
TOPIC_FOOT_WRENCH = "hopper/foot/wrench"
TOPIC_CLOCK = "clock"
# --- topics (control) -------------------------------------------------------
TOPIC_COMMAND = "hopper/command"
TOPIC_CONTROLLER_PHASE = "hopper/controller_phase"
TOPIC_CMD_VEL = "cmd_vel"
TOPIC_DESIRED_HEIGHT = "hopper/desired_height"
TOPIC_DESIRED_POSITION = "hopper/desired_position"
# --- topics (safety) --------------------------------------------------------
TOPIC_DIAGNOSTICS = "/diagnostics"   #: diagnostic_msgs/DiagnosticArray, every node's health
TOPIC_ESTOP = "hopper/estop"         #: std_msgs/Bool; True latches the e-stop (reset: service)
# --- services (node-private: ~/ resolves to <namespace>/<node>/...) ----------
SRV_PAUSE = "~/pause"                #: sim: std_srvs/SetBool
#: sim: rosgraph_msgs/Clock, latched, once per hold: the stamp of the state it holds back
#: (``hold_at``); the teleop's sync mode waits on this instead of the 1 kHz /clock
PRIVATE_HELD = "~/held"
#: record: rosgraph_msgs/Clock, latched: first once the recorder has matched the writers
#: (it is ready), then after each batch that wrote a newer state, the stamp of the newest
#: /joint_states in the bag (a lockstep sim keeps pace with it: its ``recorder``)
PRIVATE_RECORDED = "~/recorded"
#: controller: std_msgs/Empty, latched, once: its readers have matched the writers of the
#: sim's states (a lockstep sim given its name, ``controller``, holds its first state for it)
PRIVATE_READY = "~/ready"
SRV_RESET = "~/reset"                #: sim, controller: std_srvs/Trigger
SRV_RESET_ESTOP = "~/reset_estop"    #: controller: std_srvs/Trigger


def private(service: str, node: str) -> str:
    """``~/pause`` of node ``sim`` as another node of its namespace names it: ``sim/pause``."""
    return node.rstrip("/") + service[1:]


#: the clock rclpy's time source subscribes to (use_sim_time), whatever the namespace
GLOBAL_CLOCK = "/clock"


def normalize_namespace(namespace: str) -> str:
    """A namespace as ROS writes it: ``""``/``"/"`` -> ``"/"``, ``"a/"`` -> ``"/a"``.

    Raises ValueError for one that is not a valid ROS namespace (tokens of letters,
    digits and ``_``, not starting with a digit, no empty token).
    """
    text = str(namespace).strip()
    tokens = text.strip("/").split("/") if text.strip("/") else []
    for tok in tokens:
        if not tok or not (tok[0].isalpha() or tok[0] == "_") or \
                not all(ch.isalnum() or ch == "_" for ch in tok) or not tok.isascii():
            raise ValueError(f"namespace {namespace!r}: not a ROS namespace (tokens of "
                             "letters, digits and _, each not starting with a digit, "
                             "separated by single /)")
    return "/" + "/".join(tokens)


def resolve(name: str, namespace: str = "/") -> str:
    """The absolute name of topic ``name`` (relative or absolute) in ``namespace``."""
    if name.startswith("/"):
        return name
    ns = normalize_namespace(namespace)
    return ("" if ns == "/" else ns) + "/" + name


def relative(name: str, known) -> tuple[str, str] | None:
    """(namespace, relative name) of a resolved ``name`` whose tail is one of ``known``
    (relative names; absolute ones must match exactly), or None.

    ``/odom`` -> ("/", "odom"), ``/a/b/odom`` -> ("/a/b", "odom"); a name written
    without the leading slash (``odom``) is taken as resolved at the root.
    """
    full = name if name.startswith("/") else "/" + name
    for rel in sorted(known, key=len, reverse=True):   # the longest tail that fits
        if rel.startswith("/"):
            if full == rel:
                return "/", rel
        elif full == "/" + rel:
            return "/", rel
        elif full.endswith("/" + rel):
            ns = full[:-len(rel) - 1]
            try:
                return normalize_namespace(ns), rel
            except ValueError:
                continue
    return None


#: topic -> ROS 2 message type, for every topic hopper_sim writes to a bag
TOPIC_TYPES = {
    TOPIC_JOINT_STATES: "sensor_msgs/msg/JointState",
    TOPIC_ODOM: "nav_msgs/msg/Odometry",
    TOPIC_CONTACT: "std_msgs/msg/UInt8",
    # No single standard message holds a point *and* a force, so the foot is two
    # topics with identical stamps: /hopper/foot (PointStamped, foot position in
    # "odom") and /hopper/foot/wrench (WrenchStamped in "odom": force = ground
    # reaction on the foot (Fx, 0, Fy), torque = 0, a point foot carries none).
    TOPIC_FOOT: "geometry_msgs/msg/PointStamped",
    TOPIC_COMMAND: "sensor_msgs/msg/JointState",
    TOPIC_CONTROLLER_PHASE: "std_msgs/msg/UInt8",
    TOPIC_CMD_VEL: "geometry_msgs/msg/TwistStamped",
    TOPIC_DESIRED_HEIGHT: "std_msgs/msg/Float64",
    TOPIC_DESIRED_POSITION: "geometry_msgs/msg/PointStamped",
}
TOPIC_TYPES[TOPIC_FOOT_WRENCH] = "geometry_msgs/msg/WrenchStamped"
TOPIC_TYPES[TOPIC_DIAGNOSTICS] = "diagnostic_msgs/msg/DiagnosticArray"
TOPIC_TYPES[TOPIC_ESTOP] = "std_msgs/msg/Bool"
#: header-less topic -> the stamped topic its publisher sends just before it, one for one
#: (the recorder logs it at that topic's latest stamp; the loader pairs them by order)
COMPANION = {TOPIC_CONTACT: TOPIC_JOINT_STATES, TOPIC_CONTROLLER_PHASE: TOPIC_COMMAND}


class Contact(IntEnum):
    """Values of ``/hopper/contact`` (std_msgs/UInt8)."""

    FLIGHT = 0
    STANCE = 1  # foot below the ground surface, y0 < 0 (paper, Sec. II)


class ControllerPhase(IntEnum):
    """Values of ``/hopper/controller_phase`` (std_msgs/UInt8).

    The state entered at each of the paper's four events (Sec. III): the
    sequencer is in FLIGHT_UP after LIFT-OFF, FLIGHT_DOWN after TOP,
    STANCE_DOWN (compression) after TOUCHDOWN and STANCE_UP (thrust) after BOTTOM.
    """

    FLIGHT_UP = 0    # after LIFT-OFF
    FLIGHT_DOWN = 1  # after TOP
    STANCE_DOWN = 2  # after TOUCHDOWN
    STANCE_UP = 3    # after BOTTOM
    SAFE = 10        # safe output (watchdog / e-stop), see issue on safety


# --- QoS (plain data; hopper_sim.ros.qos builds rclpy profiles from it) ----------
# Every hopper topic is RELIABLE + VOLATILE + KEEP_LAST.  A reliable publisher
# serves both reliable and best-effort subscribers; a volatile subscription
# matches both volatile and transient-local publishers, so ``ros2 topic pub``
# with its defaults (reliable, volatile, depth 10) reaches every setpoint topic.
# Publishers of the 1 kHz streams keep 5000 samples: with KEEP_LAST a publisher
# never blocks a slow reliable reader, and a sample the reader missed can be repaired
# only while the publisher still holds it.  The reader asks again only after the next
# heartbeat (Fast DDS's default period is 3 s), so the history must outlast that:
# 1000 (1 s) lost 1,525 scattered states of 20,000 in a realtime run with the recorder
# starved by two busy cores (5000: none, twice); 100 lost 430 of 41,000 under the
# fuzzer.  The controller's /hopper/command and phase are 1 kHz streams too (100 lost
# 221 consecutive commands of 3000 in the two-namespace test under load).  Memory is
# taken only by what is held (~0.3 kB a message).
QOS_SENSOR = {"reliability": "reliable", "durability": "volatile", "depth": 5000}
QOS_COMMAND = {"reliability": "reliable", "durability": "volatile", "depth": 5000}
QOS_CLOCK = {"reliability": "reliable", "durability": "volatile", "depth": 100}
#: the control loop's own subscriptions (sim <- command, controller <- sensors):
#: the newest sample is what matters, a short queue is enough
QOS_CONTROL_IN = {"reliability": "reliable", "durability": "volatile", "depth": 10}
#: the sim's /hopper/command subscription: it applies the newest, but must see (and count)
#: every bad one; a command is cheap to take, so a deep queue costs little after a stall.
#: 1000: the controller's 1 kHz and another publisher's burst over a stall of the sim of
#: a good part of a second (100 was 67 ms of a 1.5 kHz mix on a loaded machine)
QOS_COMMAND_IN = {"reliability": "reliable", "durability": "volatile", "depth": 1000}
#: setpoints: every one counts (a schedule, a burst of bad ones to count): a deep queue
QOS_SETPOINT = {"reliability": "reliable", "durability": "volatile", "depth": 100}
#: the recorder's subscriptions: deep queues, so a burst never overflows them.  A
#: sample that arrived but is not yet taken is dropped from a full KEEP_LAST queue
#: without a lost event: 2000 (2 s of a 1 kHz stream) lost 124-208 of 60,000 states
#: with the recorder starved under the fuzzer and a busy core.  Memory is taken only
#: by what waits (~1 kB a message): none when the recorder keeps up.
QOS_RECORD = {"reliability": "reliable", "durability": "volatile", "depth": 10000}
#: /diagnostics: as diagnostic_updater publishes it (reliable, volatile)
QOS_DIAGNOSTICS = {"reliability": "reliable", "durability": "volatile", "depth": 100}
#: /hopper/estop: volatile, so ``ros2 topic pub`` with its defaults reaches it; the latch
#: is in the controller (a False message does not release it, only the reset service);
#: a deep queue: no e-stop may be overwritten by a burst on the topic before it is taken
QOS_ESTOP = {"reliability": "reliable", "durability": "volatile", "depth": 100}
#: visualization (RViz/Foxglove): markers at a low rate, latest only matters
QOS_MARKERS = {"reliability": "reliable", "durability": "volatile", "depth": 1}
TOPIC_MARKERS = "hopper/markers"    #: visualization_msgs/MarkerArray, ~30 Hz
# --- visualization: frames and the robot model (REP 105: odom -> base_link) ---------
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_ROBOT_DESCRIPTION = "robot_description"   # relative, as robot_state_publisher's
#: robot_state_publisher's QoS: /tf as tf2 broadcasters offer it; /tf_static and
#: /robot_description transient local, depth 1, so a late subscriber gets the latest
QOS_TF = {"reliability": "reliable", "durability": "volatile", "depth": 100}
QOS_LATCHED = {"reliability": "reliable", "durability": "transient_local", "depth": 1}
#: topics the bags carry for RViz2 / Foxglove, computed from the states (never subscribed
#: by the recorder: it makes them itself)
VIZ_TOPIC_TYPES = {
    TOPIC_TF: "tf2_msgs/msg/TFMessage",
    TOPIC_TF_STATIC: "tf2_msgs/msg/TFMessage",
    TOPIC_ROBOT_DESCRIPTION: "std_msgs/msg/String",
    TOPIC_MARKERS: "visualization_msgs/msg/MarkerArray",
}
#: /tf and markers in bags and the Foxglove server: the first state of each 10 ms slot.
#: Viewers draw at <= 60 Hz; at 1 kHz the frames would double a bag's size for nothing.
VIZ_RATE_HZ = 100.0
#: the QoS each topic's publisher offers (the hopper nodes'; a bag's offered_qos_profiles)
OFFERED_QOS = {
    **dict.fromkeys((TOPIC_JOINT_STATES, TOPIC_ODOM, TOPIC_CONTACT, TOPIC_FOOT,
                     TOPIC_FOOT_WRENCH), QOS_SENSOR),
    TOPIC_CLOCK: QOS_CLOCK,
    TOPIC_COMMAND: QOS_COMMAND, TOPIC_CONTROLLER_PHASE: QOS_COMMAND,
    **dict.fromkeys((TOPIC_CMD_VEL, TOPIC_DESIRED_HEIGHT, TOPIC_DESIRED_POSITION), QOS_SETPOINT),
    TOPIC_DIAGNOSTICS: QOS_DIAGNOSTICS, TOPIC_ESTOP: QOS_ESTOP,
    TOPIC_TF: QOS_TF, TOPIC_TF_STATIC: QOS_LATCHED, TOPIC_ROBOT_DESCRIPTION: QOS_LATCHED,
    TOPIC_MARKERS: QOS_MARKERS,
}
#: the Foxglove server's subscriptions to the states: best effort, so a slow viewer never
#: holds up a reliable publisher (a dropped frame is redrawn by the next one)
QOS_VIZ_IN = {"reliability": "best_effort", "durability": "volatile", "depth": 10}
#: plottable values (Foxglove live): speed, desired speed, body angle, controller phase
FOXGLOVE_PLOT_CHANNEL = "/hopper/plot"
TOPIC_PUSH = "hopper/push"          #: geometry_msgs/WrenchStamped, force on the body CG
