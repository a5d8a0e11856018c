"""The nodes' parameters as ROS tools see them: DescribeParameters gives each one's type,
range (the ParamGroup's bounds), unit and meaning, and read-only flags; sets are typed."""
from __future__ import annotations

from dataclasses import fields

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers import domain, procs, ros_env, ros_node, spin_until  # noqa: F401

from hopper_control.params import ControllerParams
from hopper_control.safety import SafetyParams, SetpointLimits
from hopper_sim.model.params import ActuatorParams, IntegratorParams, ModelParams
from hopper_sim.ros import controller_node, sim_node
from hopper_sim.ros.node_params import NODE_GROUPS

pytestmark = pytest.mark.ros

#: node -> the groups it declares (besides its own, NODE_GROUPS)
DECLARED = {"sim": (ModelParams, ActuatorParams, IntegratorParams, SafetyParams),
            "controller": (ControllerParams, ModelParams, ActuatorParams, SetpointLimits,
                           SafetyParams),
            "teleop": (), "record": (), "viz": ()}
READ_ONLY = {"sim": set(sim_node.READ_ONLY), "controller": set(controller_node.READ_ONLY),
             "teleop": {f.name for f in fields(NODE_GROUPS["teleop"])},
             "record": {"bag", "storage", "flush_period", "topics", "scenario", "rt_priority",
                        "nice"},
             "viz": {"port", "host", "latch_period"}}


def _call(node, ex, srv_type, name: str, request):
    """The answer to ``request`` (a query: sending it again changes nothing), sent up to
    four times, 5 s apart, 20 s in all as before.  A server in rmw_fastrtps waits only
    100 ms for the client's response reader to match and otherwise drops the response
    (ros2/rmw_fastrtps#467); service_is_ready does not cover that reader.  One request
    of a full suite run went unanswered for 20 s that way (2026-12-24, once in three)."""
    client = node.create_client(srv_type, name)
    assert spin_until(ex, client.service_is_ready, 60), f"{name} not ready"
    for _ in range(4):
        fut = client.call_async(request)
        if spin_until(ex, fut.done, 5):
            return fut.result()
    raise AssertionError(f"{name}: no answer to 4 requests in 20 s")


def test_describe_parameters_types_ranges_units_read_only(tmp_path, procs, ros_node):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import (
        DescribeParameters,
        GetParameters,
        ListParameters,
        SetParameters,
    )

    dom = domain(64)
    procs("sim", ["-p", "mode:=realtime", "-p", "start_paused:=true",
                  "-p", "duration:=5"], dom, tmp_path / "sim.log")    # an integer for a double
    procs("controller", ["-p", "wait_for_subscribers:=0"], dom, tmp_path / "controller.log")
    procs("teleop", ["-p", "scenario:=fig10", "-p", "wait_for_subscribers:=100"], dom,
          tmp_path / "teleop.log")
    procs("record", ["-p", f"bag:={tmp_path / 'bag'}"], dom, tmp_path / "record.log")
    procs("viz", ["-p", "port:=0"], dom, tmp_path / "viz.log")     # any free port
    node, ex = ros_node(dom)
    T = ParameterType
    kinds = {float: T.PARAMETER_DOUBLE, int: T.PARAMETER_INTEGER, bool: T.PARAMETER_BOOL,
             str: T.PARAMETER_STRING}
    for name, own in NODE_GROUPS.items():
        listed = _call(node, ex, ListParameters, f"/{name}/list_parameters",
                       ListParameters.Request()).result.names
        groups = (own, *DECLARED[name])
        expected = {g.dotted(f.name): (g, f) for g in groups for f in fields(g)}
        assert set(expected) <= set(listed), (name, sorted(set(expected) - set(listed)))
        names = sorted(expected) + (["topics"] if name == "record" else [])
        descs = _call(node, ex, DescribeParameters, f"/{name}/describe_parameters",
                      DescribeParameters.Request(names=names)).descriptors
        by_name = {d.name: d for d in descs}
        for pname, (_g, f) in expected.items():
            d, m = by_name[pname], f.metadata
            kind = m.get("kind", float)
            where = f"/{name} {pname}"
            assert not d.dynamic_typing and d.type == kinds[kind], where
            assert m["doc"] in d.description, where
            if m["unit"] != "-":
                assert d.description.endswith(f"[{m['unit']}]"), (where, d.description)
            if kind is float:
                r = d.floating_point_range
                assert len(r) == 1 and (r[0].from_value, r[0].to_value) == (m["lo"], m["hi"]), \
                    where
                assert not d.integer_range
            elif kind is int:
                r = d.integer_range
                assert len(r) == 1 and (r[0].from_value, r[0].to_value, r[0].step) == \
                    (m["lo"], m["hi"], 1), where
            else:
                assert not d.floating_point_range and not d.integer_range, where
            if m.get("choices"):
                assert all(c in d.additional_constraints for c in m["choices"]), where
            assert d.read_only == (pname in READ_ONLY[name]), where
        if name == "record":
            assert by_name["topics"].type == T.PARAMETER_STRING_ARRAY
            assert by_name["topics"].read_only
        assert READ_ONLY[name] <= set(by_name), (name, READ_ONLY[name] - set(by_name))

    # sets: an integer for a double is that number; out of range, of the wrong type, or
    # read-only: refused with a reason naming the parameter
    def set_one(node_name: str, pname: str, **value):
        res = _call(node, ex, SetParameters, f"/{node_name}/set_parameters",
                    SetParameters.Request(parameters=[Parameter(
                        name=pname, value=ParameterValue(**value))]))
        return res.results[0]

    hi = ControllerParams.__dataclass_fields__["K1"].metadata["hi"]
    assert set_one("controller", "control.K1", type=T.PARAMETER_INTEGER,
                   integer_value=0).successful
    for value in ({"type": T.PARAMETER_DOUBLE, "double_value": 2.0 * hi},
                  {"type": T.PARAMETER_STRING, "string_value": "0.1"},
                  {"type": T.PARAMETER_DOUBLE, "double_value": float("nan")}):
        r = set_one("controller", "control.K1", **value)
        assert not r.successful and ("K1" in r.reason or "type" in r.reason), (value, r)
    r = set_one("sim", "mode", type=T.PARAMETER_STRING, string_value="lockstep")
    assert not r.successful and "read-only" in r.reason, r
    # `-p duration:=5` (an integer on the command line) was taken as the double 5.0
    got = _call(node, ex, GetParameters, "/sim/get_parameters",
                GetParameters.Request(names=["duration"])).values
    assert got[0].type == T.PARAMETER_DOUBLE and got[0].double_value == 5.0
