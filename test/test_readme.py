# SPDX-License-Identifier: Apache-2.0
"""
The running nodes declare what the parameter schema says (over DDS).

Names, types, descriptions, read-only flags, ranges, constraints and defaults, as
``ros2 param list/describe/get`` see them, against ptstab_ros/parameters.yaml. The tables of
docs/parameters.md are generated from the same schema (test/test_docs_parameters.py).
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
import sys
import tempfile

from ptstab_ros.node_parameters import descriptor
from ptstab_ros.param_schema import NODES, schema
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rosproc  # noqa: E402

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

# Declared by rclpy itself on every node.
STANDARD = {'use_sim_time', 'start_type_description_service'}
A = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -2.0, -2.0]
B = [0.0, 0.0, 0.0, 1.0]
# A and B are required: the nodes start with the paper example's.
GIVEN = {'A': A, 'B': B}


def node_args(node: str) -> list[str]:
    # the recorder runs with every default (its file goes to the temporary working directory)
    return [] if node == 'recorder' else ['--ros-args', '-p', f'A:={A}', '-p', f'B:={B}']


def _value(pv):
    kind = pv.type
    attr = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
            6: 'bool_array_value', 7: 'integer_array_value', 8: 'double_array_value',
            9: 'string_array_value'}.get(kind)
    value = getattr(pv, attr) if attr else None
    if kind >= 6:
        value = list(value)
    return value


@contextlib.contextmanager
def _in_directory(path: str):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def declared(node: str) -> tuple[list[str], list, list]:
    """Return the live node's parameter (names, descriptors, values), rclpy's own left out."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
    domain = rosproc.allocate_domain_id()
    try:
        env = rosproc.child_env(domain)
        with tempfile.TemporaryDirectory() as tmp, \
                _in_directory(tmp), rosproc.NodeProcess(node, node_args(node), env) as proc, \
                rosproc.RosContext(domain) as ros:
            client_node = ros.node('readme_check')

            def call(srv, name, request):
                client = client_node.create_client(srv, f'/{node}/{name}')
                assert ros.spin_until(lambda: client.service_is_ready(), 60.0, proc), proc.output()
                # A request sent as soon as the service is ready can lose its response: the
                # server's response writer may not have matched this client yet (a DDS
                # discovery race, once in 8 CI runs here). The services read only: ask again.
                for _ in range(6):
                    future = client.call_async(request)
                    if ros.spin_until(future.done, 5.0):
                        return future.result()
                    client.remove_pending_request(future)
                raise AssertionError(f'{node}/{name} did not answer 6 requests in 30 s')
            listed = call(ListParameters, 'list_parameters', ListParameters.Request()).result.names
            names = sorted(name for name in listed if name not in STANDARD)

            descs = call(DescribeParameters, 'describe_parameters',
                         DescribeParameters.Request(names=names)).descriptors
            # one name a call: a parameter declared by type only (no default) makes rclpy
            # answer a request naming it with no values at all
            values = [
                call(GetParameters, 'get_parameters', GetParameters.Request(names=[name])).values
                for name in names
            ]
    finally:
        rosproc.release_domain_id(domain)
    return names, descs, values


@pytest.mark.parametrize('node', NODES)
def test_the_node_declares_its_schema_section(node):
    params = schema().node(node)
    names, descs, values = declared(node)
    assert names == sorted(params)
    for name, desc, value in zip(names, descs, values):
        param, want = params[name], descriptor(params[name])
        assert (desc.type, desc.description, desc.read_only, desc.additional_constraints) == \
            (want.type, want.description, want.read_only, want.additional_constraints), name
        assert [(r.from_value, r.to_value) for r in desc.floating_point_range] == \
            [(r.from_value, r.to_value) for r in want.floating_point_range], name
        assert [(r.from_value, r.to_value, r.step) for r in desc.integer_range] == \
            [(r.from_value, r.to_value, r.step) for r in want.integer_range], name
        if name in GIVEN:
            assert _value(value[0]) == GIVEN[name], name
        elif param.is_array and not param.default:
            assert not value or value[0].type == 0, (name, value)   # declared without a value
        else:
            assert _value(value[0]) == param.default, name
