# SPDX-License-Identifier: Apache-2.0
"""
The parameter tables of docs/parameters.md against what the running nodes declare (over DDS).

`python test/test_readme.py` prints the tables from the live nodes (to paste into the page).
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
import re
import sys
import tempfile

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rosproc  # noqa: E402

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

PAGE = rosproc.REPO / 'docs' / 'parameters.md'
# Declared by rclpy itself on every node; the page says so in one sentence.
STANDARD = {'use_sim_time', 'start_type_description_service'}
A = '[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -2.0, -2.0]'
B = '[0.0, 0.0, 0.0, 1.0]'
# A and B have no default: start the nodes with the paper example's and show them as required.
REQUIRED = {'A', 'B'}
TYPES = {1: 'bool', 2: 'integer', 3: 'double', 4: 'string', 6: 'bool[]', 7: 'integer[]',
         8: 'double[]', 9: 'string[]'}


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


def _when(node: str, name: str, read_only: bool) -> str:
    if read_only:
        return 'start-up (read-only)'
    if node == 'controller':
        from ptstab_ros.controller_node import LIVE_PARAMETERS
        return 'live' if name in LIVE_PARAMETERS else 'next ~/start'
    if node == 'plant' and name == 'x0':
        return 'next ~/reset'
    return 'live'


def _range(desc) -> str:
    if desc.floating_point_range:
        r = desc.floating_point_range[0]
        return f'[{r.from_value:g}, {r.to_value:g}]'
    if desc.integer_range:
        r = desc.integer_range[0]
        return f'[{r.from_value}, {r.to_value}]'
    return ''


@contextlib.contextmanager
def _in_directory(path: str):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def declared(node: str) -> list[tuple[str, str, str, str, str, str]]:
    """(name, type, default, range, when, description) as the live node declares them."""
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
                for _ in range(3):
                    future = client.call_async(request)
                    if ros.spin_until(future.done, 10.0):
                        return future.result()
                    client.remove_pending_request(future)
                raise AssertionError(f'{node}/{name} did not answer 3 requests in 30 s')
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
    rows = []
    for name, desc, value in zip(names, descs, values):
        default = ('required' if name in REQUIRED else 'unset' if not value
                   else repr(_value(value[0])))
        rows.append((name, TYPES.get(desc.type, str(desc.type)), default, _range(desc),
                     _when(node, name, desc.read_only), ' '.join(desc.description.split())))
    return rows


def table(node: str, rows) -> str:
    out = [
        f'### {node}',
        '',
        '| parameter | type | default | range | takes effect | description |',
        '|---|---|---|---|---|---|',
    ]
    out += ['| ' + ' | '.join(c.replace('|', '\\|') for c in row) + ' |' for row in rows]
    return '\n'.join(out)


def page_rows(node: str) -> list[tuple[str, ...]]:
    text = PAGE.read_text()
    match = re.search(rf'^### {node}\n\n(.*?)(?:\n\n|\Z)', text, re.S | re.M)
    assert match, f"docs/parameters.md has no '### {node}' parameter table"
    lines = match.group(1).splitlines()[2:]
    return [tuple(c.strip().replace('\\|', '|') for c in re.split(r'(?<!\\)\|', line)[1:-1])
            for line in lines]


@pytest.mark.parametrize('node', ['controller', 'plant', 'recorder'])
def test_parameter_table_matches_the_node(node):
    live = [tuple(c.replace('\\|', '|') for c in row) for row in declared(node)]
    assert page_rows(node) == live, (
        'docs/parameters.md is out of date; regenerate with python test/test_readme.py'
    )


if __name__ == '__main__':
    for n in ('controller', 'plant', 'recorder'):
        print(table(n, declared(n)))
        print()
