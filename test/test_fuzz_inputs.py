"""The hostile-input generators of fuzz_inputs (no DDS): what they make is what they claim.

A fuzz test is only as good as its inputs: a "truncated" message that still parses, or a
"must refuse" label on a message a node may rightly accept, would make test_fuzz_ros
blame the nodes for the generator's mistake.
"""
from __future__ import annotations

import math
import random

import pytest

pytest.importorskip("rclpy")

import fuzz_inputs as fz
from hypothesis import HealthCheck, given, settings

from hopper_sim.model import conventions as cv

SETTINGS = settings(max_examples=80, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def test_seed_from_environment_replays_the_same_inputs(monkeypatch):
    monkeypatch.setenv("HOPPER_FUZZ_SEED", "1234")
    (r1, s1), (r2, s2) = fz.make_rng(), fz.make_rng(99)
    assert s1 == s2 == 1234
    a = [x.describe() for x in fz.topic_inputs(r1, 300)]
    b = [x.describe() for x in fz.topic_inputs(r2, 300)]
    assert a == b
    monkeypatch.delenv("HOPPER_FUZZ_SEED")
    assert fz.make_rng(99)[1] == 99


@SETTINGS
@given(fz.strategy(fz.TRUNCATED))
def test_truncated_is_a_strict_prefix_labelled_by_what_rclpy_reads(x):
    base = fz.base_bytes(x.target)
    assert len(x.payload) < len(base) and base.startswith(x.payload)
    ok, ok_bag = fz.readable(x.target, x.payload)
    assert x.refuse == {n for n in fz.TOPICS[x.target].subscribers
                        if not (ok_bag if n == fz.RECORD else ok)}


@SETTINGS
@given(fz.strategy(fz.LAYOUT))
def test_other_layout_has_the_template_length(x):
    assert len(x.payload) == len(fz.base_bytes(x.target))
    ok, ok_bag = fz.readable(x.target, x.payload)
    subs = fz.TOPICS[x.target].subscribers
    assert (fz.RECORD in x.refuse) == (fz.RECORD in subs and not ok_bag)
    assert set(x.refuse) - {fz.RECORD} == ({n for n in subs if n != fz.RECORD} if not ok
                                            else set())


@SETTINGS
@given(fz.strategy(fz.BOUNDARY))
def test_nonfinite_boundary_values_must_be_refused_by_every_reader(x):
    if x is None:   # a topic without float fields
        return
    value = float(x.note.split(" = ")[1])
    spec = fz.TOPICS[x.target]
    if not math.isfinite(value):
        assert x.refuse == frozenset(spec.subscribers)
    assert fz.readable(x.target, fz.serialize(x.payload)) == (True, True)


def test_the_base_messages_are_valid_and_every_topic_and_class_is_made():
    for topic in fz.TOPICS:
        assert fz.readable(topic, fz.base_bytes(topic)) == (True, True), topic
    xs = fz.topic_inputs(random.Random(5), 4000)
    assert {x.cls for x in xs} == set(fz.TOPIC_CLASSES)
    assert {x.target for x in xs if x.kind == "pub"} == set(fz.TOPICS)
    for cls in (fz.RAW, fz.TRUNCATED, fz.BITFLIP):
        assert {x.target for x in xs if x.cls == cls} == set(fz.TOPICS), cls
    # a burst never holds more than half the shallowest queue it goes to
    bursts = {}
    for x in xs:
        if x.burst:
            bursts.setdefault(x.burst, []).append(x)
    assert bursts
    for b in bursts.values():
        assert len({x.target for x in b}) == 1
        assert len(b) <= max(2, fz.TOPICS[b[0].target].depth // 2)
    # e-stops are released, pauses resumed, in the same service step
    steps = [x.note for x in xs if x.cls == fz.SERVICE]
    assert steps.count("e-stop True") == steps.count("reset_estop")
    assert steps.count("pause") == steps.count("resume")
    efforts = [x for x in xs if x.cls == fz.EFFORT]
    assert efforts and all(x.refuse == {fz.SIM} for x in efforts)


def test_parameter_values_cover_every_type_and_codes_outside_the_enum():
    from rcl_interfaces.msg import ParameterType as T
    from rcl_interfaces.msg import ParameterValue
    enum = {getattr(T, k) for k in dir(T) if k.startswith("PARAMETER_")}
    for type_, ro in ((T.PARAMETER_DOUBLE, False), (T.PARAMETER_INTEGER, False),
                      (T.PARAMETER_BOOL, False), (T.PARAMETER_STRING, False),
                      (T.PARAMETER_DOUBLE, True)):
        info = fz.ParamInfo("p", type_, ParameterValue(type=type_), ro)
        vals = fz.param_values(random.Random(1), info)
        types = {v.type for _, v, _ in vals}
        assert enum <= types and types - enum, type_
        for cls, v, refuse in vals:
            if v.type not in enum or v.type == T.PARAMETER_NOT_SET or ro:
                assert refuse and cls == (fz.PARAM_TYPE if v.type not in enum or
                                          v.type == T.PARAMETER_NOT_SET else cls)
            if v.type == type_ and not ro and type_ in (T.PARAMETER_BOOL, T.PARAMETER_STRING):
                assert not refuse      # a bool for a bool, a string for a string: may be fine
        if type_ == T.PARAMETER_DOUBLE and not ro:
            nan = [r for _, v, r in vals if v.type == T.PARAMETER_DOUBLE and
                   math.isnan(v.double_value)]
            assert nan == [True]


def test_interleave_keeps_each_stream_in_order_and_bursts_whole():
    rng = random.Random(3)
    a = fz.topic_inputs(rng, 500)
    b = [fz.Input(fz.PARAM, "param", "sim", i) for i in range(200)]
    out = fz.interleave(rng, a, b)
    assert len(out) == len(a) + len(b)
    assert [x for x in out if x.kind == "param"] == b
    assert [x for x in out if x.kind != "param"] == a
    for i, x in enumerate(out[1:], 1):
        if x.burst and out[i - 1].burst != x.burst:
            assert all(y.burst != x.burst for y in out[:i])   # a burst is not split
    assert cv.TOPIC_COMMAND in fz.TOPICS
