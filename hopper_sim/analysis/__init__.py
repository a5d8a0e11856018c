"""Bag analysis for hopper_sim: load runs, find hop events, plot the paper's figures, report.

No ROS import here: bags are read with numpy (and rosbags' typestore for odd
messages), figures drawn with matplotlib (imported only by ``figures``).

    from hopper_sim.analysis import load_run
    run = load_run("runs/fig10")
"""
from __future__ import annotations

from hopper_sim.analysis.load import load_run
from hopper_sim.run.errors import (
                     BagError,
                     BagNotFoundError,
                     EmptyBagError,
                     MissingTopicError,
                     TruncatedBagWarning,
                     WrongTypeError,
)
from hopper_sim.run.rundata import Events, Recovery, Run, Topic, find_events

__all__ = ["BagError", "BagNotFoundError", "EmptyBagError", "Events", "MissingTopicError",
           "Recovery", "Run", "Topic", "TruncatedBagWarning", "WrongTypeError", "find_events",
           "load_run"]
