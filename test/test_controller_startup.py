# SPDX-License-Identifier: Apache-2.0
"""
The controller's start-up refusals in process: every bad parameter set of bad_parameters.py.

``controller_node.start_node`` is the executable's start-up path (``main`` prints the line of
its StartUpRefused and exits 2): here it runs in this process on an rclpy context initialized
with the same command line as the executable gets (the paper example plus `-p` overrides, as
rclpy parses them), on a private domain. A few cases run as executables over DDS too
(test_robustness.py: exit code 2, exactly one stderr line, no traceback).
"""
from __future__ import annotations

import re
from typing import Iterator

from bad_parameters import BAD_DESIGNS, STARTUP_CASES
from peers import controller_args
import pytest
import rosproc


def refusal(domain: int, overrides: list[str]) -> str | None:
    """Return the line the controller refuses to start with, None if it starts."""
    import rclpy
    from rclpy.context import Context
    from ptstab_ros.controller_node import start_node, StartUpRefused
    args = ['controller'] + controller_args(*overrides)
    context = Context()
    rclpy.init(args=args, context=context, domain_id=domain)
    try:
        try:
            node = start_node(args, context=context)
        except StartUpRefused as refused:
            if refused.node is not None:
                refused.node.destroy_node()
            return refused.line
        node.destroy_node()
        return None
    finally:
        context.try_shutdown()


@pytest.fixture(scope='module')
def domain() -> Iterator[int]:
    domain = rosproc.allocate_domain_id()
    yield domain
    rosproc.release_domain_id(domain)


def test_the_paper_example_starts(domain):
    assert refusal(domain, []) is None


@pytest.mark.parametrize('case', STARTUP_CASES)
def test_bad_parameter_at_startup_is_refused_with_one_line(domain, case):
    line = refusal(domain, BAD_DESIGNS[case][0])
    assert line is not None, f'{case}: the controller started'
    assert '\n' not in line and line == ' '.join(line.split()), line
    assert line.startswith('controller: invalid '), line
    assert re.search(BAD_DESIGNS[case][2], line), line
