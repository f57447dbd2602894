# SPDX-License-Identifier: Apache-2.0
"""Shared pytest fixtures: a private ROS domain per test, child environments, rclpy contexts."""
from __future__ import annotations

import os
from pathlib import Path
import sys
from typing import Iterator

import pytest

# Localhost-only discovery for this process's own nodes too (set before rclpy is imported):
# without it DDS sends multicast out of the machine's network interface.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Small matrices: a multi-threaded BLAS only adds contention (see ptstab_ros/__init__.py);
# set before any test module imports numpy.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')
# No design-progress lines from `ptstab` child processes unless a test asks for them
# (test_cli sets PTSTAB_PROGRESS_AFTER itself): on a loaded host any design takes long enough
# to print one, and the one-line error tests count stderr's lines.
os.environ.setdefault('PTSTAB_PROGRESS_AFTER', '1e9')
sys.path.insert(0, str(Path(__file__).resolve().parent))

import rosproc  # noqa: E402

REPO = rosproc.REPO
# The sources the linters check (test_flake8.py, test_pep257.py; the Makefile's LINT_PATHS).
LINT_PATHS = [str(REPO / p)
              for p in ('ptstab_ros', 'plant_sim', 'test', 'bench', 'launch', 'setup.py')]
PAPER_EXAMPLE = REPO / 'config' / 'paper_example.yaml'


@pytest.fixture(scope='module')
def paper_params() -> dict:
    """Return the paper example's parameters (config/paper_example.yaml)."""
    from ptstab_ros.core.params import load_params_file
    return load_params_file(str(PAPER_EXAMPLE))


@pytest.fixture(scope='module')
def paper_design(paper_params):
    """Return the paper example's Design, built offline once per module."""
    from ptstab_ros.core.design import Design
    from ptstab_ros.core.params import spec_from_params
    return Design(spec_from_params(paper_params))


@pytest.fixture
def domain_id() -> Iterator[int]:
    """Yield a ROS_DOMAIN_ID no other test (of this or a parallel run) is using."""
    domain = rosproc.allocate_domain_id()
    yield domain
    rosproc.release_domain_id(domain)


@pytest.fixture
def node_env(domain_id: int, tmp_path: Path) -> dict[str, str]:
    """Environment for node processes on this test's domain (logs under tmp_path)."""
    return rosproc.child_env(domain_id, {'ROS_LOG_DIR': str(tmp_path / 'ros_log')})


@pytest.fixture
def ros(domain_id: int) -> Iterator[rosproc.RosContext]:
    """Yield an initialized rclpy Context on this test's domain, with an executor."""
    with rosproc.RosContext(domain_id) as ctx:
        yield ctx


def copy_messages(log, writer):
    """
    Copy every channel and message of a read run into an McapRunWriter, as logged.

    The run as ptstab_ros.mcap_reader.read_run reads it; design records are the caller's.
    """
    for topic, type_name in log.types.items():
        writer.add_channel(topic, type_name)
    for topic, records in log.raw.items():
        for log_time, data in records:
            writer.write(topic, data, log_time)


@pytest.fixture(scope='session')
def paper_run(tmp_path_factory: pytest.TempPathFactory):
    """
    Record the paper example over DDS at 1 ms, certified for the rate, once per session.

    Plant, controller and recorder processes (ptstab_ros.demo.run_demo, then `ptstab check`),
    read by test_closed_loop.py and test_certified_loop.py (test/loop_runs.py).
    """
    import loop_runs
    return loop_runs.record_paper_run(tmp_path_factory.mktemp('paper_run'))


# Fixtures that give a test a ROS 2 domain: such a test talks DDS to node processes.
_MULTI_PROCESS_FIXTURES = {'node_env', 'ros', 'domain_id', 'paper_run'}


# `make test` runs the suite on parallel workers (pytest-xdist, --dist loadgroup): the tests
# of a module that use a module-scoped fixture (a start-up batch, the analyses of the
# recorded fixtures) are one group, so that fixture is built once; the tests that read the
# session's recorded paper run share a group, so it is recorded once; every other test goes
# to whichever worker is free (the 28 certificate references of test_certificate_general do
# not run one after another). The shared run and the modules that take longest
# (--durations) are handed out first, so that none of them starts last on an idle machine.
_SHARED_FIXTURE = 'paper_run'
_LONGEST_FIRST = ('test_certificate_general', 'test_robustness', 'test_ros2cli',
                  'test_live_changes', 'test_closed_loop', 'test_certified_loop',
                  'test_controller', 'test_loop_guards', 'test_replay', 'test_check',
                  'test_extended', 'test_cli', 'test_plant', 'test_recorder', 'test_classes',
                  'test_launch', 'test_robot')


def _module(item: pytest.Item) -> str:
    return item.module.__name__ if getattr(item, 'module', None) else item.nodeid


def _module_scoped(item: pytest.Item) -> bool:
    """Return whether the item uses a fixture built once per module (or class)."""
    info = getattr(item, '_fixtureinfo', None)
    defs = info.name2fixturedefs.values() if info is not None else ()
    return any(d.scope in ('module', 'class', 'package') for chain in defs for d in chain)


@pytest.hookimpl(tryfirst=True)   # before xdist's worker reads the groups into the node ids
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test on a ROS 2 domain as integration; group and order them for xdist."""
    for item in items:
        if _MULTI_PROCESS_FIXTURES & set(getattr(item, 'fixturenames', ())):
            item.add_marker(pytest.mark.integration)
    # The tests of the shared fixture share a group; a module with a module-scoped fixture
    # has a group for the tests that use it; every other test goes to any worker.
    groups: dict[str, str] = {}   # node id -> group
    for item in items:
        if _SHARED_FIXTURE in getattr(item, 'fixturenames', ()):
            groups[item.nodeid] = _SHARED_FIXTURE
        elif _module_scoped(item):
            groups[item.nodeid] = _module(item)
    for item in items:
        if item.nodeid in groups:
            item.add_marker(pytest.mark.xdist_group(groups[item.nodeid]))
    rank = {module: k for k, module in enumerate(_LONGEST_FIRST)}
    # The shared run first (its recording is the longest set-up), then the longest modules.
    # Stable: a module's tests keep their order.
    items.sort(key=lambda item: -1 if groups.get(item.nodeid) == _SHARED_FIXTURE
               else rank.get(_module(item).rpartition('.')[2], len(_LONGEST_FIRST)))
