"""Stopping test processes started in their own sessions (no ROS import: the Dask tests
use it too)."""
from __future__ import annotations

import os
import signal
import subprocess


def stop_group(p: subprocess.Popen, wait: float = 20.0, sig: int = signal.SIGINT) -> None:
    """Stop a process started with its own session: ``sig`` to its group (SIGINT: the
    launcher and its nodes close their bags), SIGKILL if it has not ended within
    ``wait`` s."""
    if p.poll() is not None:
        return
    os.killpg(p.pid, sig)
    try:
        p.wait(wait)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
