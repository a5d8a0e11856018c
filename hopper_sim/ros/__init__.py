"""The ROS 2 node suite: sim, controller, teleop, record, and ``hopper launch``.

The nodes are thin: they convert messages and parameters and call the cores
(:mod:`hopper_sim.physics.sim`, :mod:`hopper_control.controller`, :mod:`hopper_sim.run.bag`).
Shared glue (QoS, parameter declaration, message classes, spinning) is in
:mod:`hopper_sim.ros.common`; the messages' bytes come from :mod:`hopper_sim.run.wire`.
"""
