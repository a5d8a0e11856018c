"""Build script for the hopper_sim ROS 2 package (build type ament_python).

colcon builds it with ``setup.py egg_info build install --prefix ...``; pip
users install it with ``pip install -e .`` (see setup.cfg for where the
console scripts go in each case).
"""

import os
import re
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'hopper_sim'
HERE = os.path.dirname(os.path.abspath(__file__))


def _files(pattern):
    # Paths relative to this file, as colcon and wheels expect, whatever the
    # current directory is.
    return sorted(glob(pattern, root_dir=HERE))


def _version():
    # the one statement of the version: hopper_sim/__init__.py (read, not imported:
    # importing would need the dependencies at build time)
    with open(os.path.join(HERE, PACKAGE, '__init__.py')) as f:
        return re.search(r'^__version__ = "([^"]+)"', f.read(), re.M).group(1)


setup(
    name=PACKAGE,
    version=_version(),
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        # the params files and the suite's Fast DDS profile (app/launcher.py: ros_env)
        ('share/' + PACKAGE + '/config', _files('config/*.yaml') + _files('config/*.xml')),
        ('share/' + PACKAGE + '/config/scenarios', _files('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/launch', _files('launch/*.py')),
        # the robot model, the Foxglove layout and the RViz2 config (README: seeing the robot)
        ('share/' + PACKAGE + '/urdf', _files('urdf/*.urdf')),
        ('share/' + PACKAGE + '/viz', _files('viz/*.json') + _files('viz/*.rviz')),
    ],
    # rclpy and the message packages come from ROS (apt) or from the
    # ros-jazzy-* wheels, never from here.
    install_requires=[
        'numpy',
        'numba',
        'rosbags~=0.11.9',   # its internals are used (run/rosbags_compat.py): the minor we test
        'backports.zstd; python_version < "3.14"',
        'mcap>=1.1,<2',      # its stream reader is subclassed (run/rawbag.py _Records)
        'pyyaml',
        'matplotlib',
        'tqdm',              # progress bars: hopper sweep, run, analyze (app/progress.py)
        'distributed',       # hopper sweep --workers / --scheduler (app/sweep_cli.py; brings dask)
    ],
    extras_require={
        # pytest-xdist: tools/run_tests.sh runs the tests without DDS on every core
        'test': ['pytest', 'pytest-xdist', 'sympy', 'hypothesis', 'ruff', 'import-linter',
                 'yourdfpy', 'urdf-parser-py', 'websockets'],
        # hopper viz: the Foxglove WebSocket server (hopper_sim/ros/viz_node.py)
        'viz': ['foxglove-sdk'],
    },
    python_requires='>=3.10',
    zip_safe=False,
    maintainer='hopper_sim developers',
    maintainer_email='hopper_sim@example.org',
    description="Simulation of Raibert and Brown's (1984) planar one-legged hopper",
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'hopper = hopper_sim.app.cli:main',
            'sim = hopper_sim.ros.sim_node:main',
            'controller = hopper_sim.ros.controller_node:main',
            'teleop = hopper_sim.ros.teleop_node:main',
            'record = hopper_sim.ros.record_node:main',
            'viz = hopper_sim.ros.viz_node:main',
        ],
    },
)
