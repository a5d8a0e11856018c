"""The physics core: equations of motion (Appendix I), the hybrid integrator, the Simulator.

Imports only :mod:`hopper_sim.model`.
"""
