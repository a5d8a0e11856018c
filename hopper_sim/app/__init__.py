"""The applications on top: the ``hopper`` command line, ``hopper launch`` and the benchmarks.

The only layer that may import every other one.
"""
