"""Model facts: parameters, conventions, the named state and its kinematics, energy (eqs. 7-16).

The bottom layer: imports nothing of hopper_sim or hopper_control.
"""
