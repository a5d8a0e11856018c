"""Runs: scenarios, the setpoint schedule, the headless runner, the wire codec and bag I/O.

Drives the physics core and the controller core without DDS; imports no rclpy.
"""
