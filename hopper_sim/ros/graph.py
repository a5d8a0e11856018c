"""Who is already on the domain: the nodes of a namespace, before a suite starts there.

``python -m hopper_sim.ros.graph NAMESPACE [SECONDS]`` joins the domain of its
environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE) as a node of its own,
listens until a node of NAMESPACE shows up or ``SECONDS`` have passed (default
6), and prints the names of the nodes found there, one a line.  The window: on
this 2-core machine, with a sim ticking at 1 kHz, a fresh probe saw the running
node at once or after 2.1-2.8 s (16 probes, 8 of them with both cores busy;
timed from its node's creation), and a 3.5 s window missed it once in a loaded
CI run: Fast DDS announces a participant every ~3 s, and a probe that missed
the first exchange waits for the next.  6 s covers two announcements.  A node
discovery has not revealed by then goes unnoticed (best effort, as any graph
query); a free namespace costs the whole window.  ``hopper launch`` runs it in a
process of its own, with the environment it gives the nodes, so that its own
process holds no ROS context.
"""
from __future__ import annotations

import sys
import time

#: how long the probe listens by default [s]
DISCOVERY_WINDOW = 6.0


def nodes_in(namespace: str, window: float = DISCOVERY_WINDOW) -> list[str]:
    """Names of the nodes of ``namespace`` (``/``, ``/a``) seen within ``window`` seconds."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    try:
        node = rclpy.create_node("hopper_namespace_probe", context=ctx,
                                 start_parameter_services=False)
        def found() -> list[str]:
            return sorted(name for name, ns in node.get_node_names_and_namespaces()
                          if ns == namespace and name != node.get_name())
        end = time.monotonic() + window
        while time.monotonic() < end and not found():
            time.sleep(0.05)   # discovery runs in DDS's threads: nothing to spin
        if found():
            time.sleep(0.2)    # the namespace's other nodes, announced with it
        names = found()
        node.destroy_node()
        return names
    finally:
        rclpy.try_shutdown(context=ctx)


def main(argv: list[str] | None = None) -> int:
    from hopper_sim.model.conventions import normalize_namespace
    args = list(sys.argv[1:] if argv is None else argv)
    if not 1 <= len(args) <= 2:
        print(__doc__, file=sys.stderr)
        return 2
    window = float(args[1]) if len(args) > 1 else DISCOVERY_WINDOW
    for name in nodes_in(normalize_namespace(args[0]), window):
        print(name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
