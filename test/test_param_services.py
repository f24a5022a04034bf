"""``ros2 param set`` against the node processes: the parameter services refuse a bad value
with a reason and apply a good one (what the CLI does: ``/<node>/set_parameters``)."""

from __future__ import annotations

import os
import time

import pytest
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor

from walk_control.bringup import Graph, default_nodes

pytestmark = pytest.mark.slow

NODES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")
#: (node, parameter, bad value, the word the reason must name, good value)
CASES = (
    ("pattern_generator", "cmd_limits.v_x", -0.1, "v_x", 0.08),
    ("zmp_controller", "observer_gain_scale", -1.0, "observer_gain_scale", 0.2),
    ("swing_leg", "step_modification.p_max_m", -1.0, "p_max_m", 0.03),
    ("ik", "leg_ik.yaw_tolerance", -0.5, "yaw_tolerance", 0.05),
)


def _double(name: str, value: float) -> Parameter:
    return Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    )


def _call(ex: SingleThreadedExecutor, client, request, timeout: float = 10.0):
    assert client.wait_for_service(timeout_sec=timeout), client.srv_name
    fut = client.call_async(request)
    end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert fut.done(), f"{client.srv_name}: no answer"
    return fut.result()


def test_param_set_refused_with_reason_then_applied(tmp_path) -> None:
    domain = (int(os.environ.get("ROS_DOMAIN_ID", "120")) + 53) % 200 + 1
    specs = [s for s in default_nodes() if s.name in NODES]  # no simulator: idle nodes
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        with Graph(specs, domain_id=domain, out_dir=tmp_path):
            node = rclpy.create_node("param_cli", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            for target, name, bad, word, good in CASES:
                setter = node.create_client(SetParameters, f"/{target}/set_parameters")
                getter = node.create_client(GetParameters, f"/{target}/get_parameters")
                res = _call(ex, setter, SetParameters.Request(parameters=[_double(name, bad)]))
                r = res.results[0]
                print(f"{target}: {name} := {bad} -> {r.successful}, {r.reason!r}")
                assert not r.successful and word in r.reason
                res = _call(ex, setter, SetParameters.Request(parameters=[_double(name, good)]))
                assert res.results[0].successful, res.results[0].reason
                got = _call(ex, getter, GetParameters.Request(names=[name]))
                print(f"{target}: {name} := {good} -> {got.values[0].double_value}")
                assert got.values[0].double_value == good
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
