"""The columns of a simulator sample row (``Simulator.record_row``, ``run_open_loop``).

A module of its own so that what reads rows (the wire codec in every node) does
not load the compiled integrator.
"""
from __future__ import annotations

from enum import IntEnum

#: names of the columns of :meth:`Simulator.record_row` / ``run_open_loop`` output
RECORD_COLUMNS = ("t", "x0", "y0", "theta1", "theta2", "w", "dx0", "dy0", "dtheta1",
                  "dtheta2", "dw", "chi", "dchi", "x2", "y2", "dx2", "dy2", "tau", "F_K",
                  "Fx", "Fy", "contact")
#: the column of each name in a row: ``row[COL.theta2]``
COL = IntEnum("COL", {name: i for i, name in enumerate(RECORD_COLUMNS)})
