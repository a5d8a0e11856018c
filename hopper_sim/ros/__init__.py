"""The ROS 2 node suite: sim, controller, teleop, record (the only layer that imports rclpy).

The ``*_node`` modules wire topics, parameters and services to the cores
(:mod:`hopper_sim.physics.sim`, :mod:`hopper_control.controller`,
:mod:`hopper_sim.run.bag`).  What is not wiring lives in plain classes without
rclpy, unit-tested without DDS: ``assembler`` (the controller's state assembly),
``setpoints`` (validate, clamp, hold until due), ``sim_loop`` (commands in,
realtime pacing, holds), ``node_params`` (the nodes' own parameters).  The glue
is one module per concern: ``qos``, ``declare`` (parameters), ``spin`` (the spin
loop and the guarded boundary every input passes), ``diagnostics``, ``markers``,
``stats``, ``codec`` / ``common`` (reading and writing serialized messages).
"""
