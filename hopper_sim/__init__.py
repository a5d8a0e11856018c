"""hopper_sim: Raibert & Brown's (1984) planar one-legged hopper on ROS 2."""

#: the one statement of the version: setup.py and package.xml are checked against it
__version__ = "0.1.0"
