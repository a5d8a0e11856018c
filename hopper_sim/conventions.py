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
Hip torque ``tau`` (eq. 1, Appendix I) acts +tau on the body and -tau on the leg,
so it is the effort of joint ``hip`` with the sign reversed: a positive ``tau``
drives ``theta1 - theta2`` negative.  ``/joint_states`` reports ``tau`` itself in
the effort of ``hip`` (the paper's convention) -- see ``HIP_EFFORT_IS_PAPER_TAU``.
"""
from __future__ import annotations

from enum import IntEnum

# --- frames -----------------------------------------------------------------
FRAME_ODOM = "odom"          #: world frame fixed to the ground, origin at x=0 on the ground
FRAME_BASE = "base_link"     #: body centre of gravity, pitched by theta2

# --- joints -----------------------------------------------------------------
JOINT_HIP = "hip"                    #: theta1 - theta2 [rad]; effort = tau [N m]
JOINT_LEG = "leg"                    #: w, foot-to-hip distance [m]; effort = F_K [N]
JOINT_LEG_ACTUATOR = "leg_actuator"  #: chi, actuator length [m]
JOINT_NAMES = (JOINT_HIP, JOINT_LEG, JOINT_LEG_ACTUATOR)
HIP_EFFORT_IS_PAPER_TAU = True

# --- topics (sensed) --------------------------------------------------------
TOPIC_JOINT_STATES = "/joint_states"
TOPIC_ODOM = "/odom"
TOPIC_CONTACT = "/hopper/contact"
TOPIC_FOOT = "/hopper/foot"
TOPIC_FOOT_WRENCH = "/hopper/foot/wrench"
TOPIC_CLOCK = "/clock"
# --- topics (control) -------------------------------------------------------
TOPIC_COMMAND = "/hopper/command"
TOPIC_CONTROLLER_PHASE = "/hopper/controller_phase"
TOPIC_CMD_VEL = "/cmd_vel"
TOPIC_DESIRED_HEIGHT = "/hopper/desired_height"
TOPIC_DESIRED_POSITION = "/hopper/desired_position"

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
