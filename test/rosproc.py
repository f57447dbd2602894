# SPDX-License-Identifier: Apache-2.0
"""
Helpers for tests that run real node processes over DDS (shared by all test modules).

Starting processes is the package's own :mod:`ptstab_ros.processes` (what the demo and
``ptstab replay`` use); this module adds what only tests need:

- :func:`allocate_domain_id` hands out a ROS_DOMAIN_ID of the test range that no other test of
  this or of a parallel pytest run holds (the lock files of ``processes.allocate_domain``).
- :func:`child_env` is ``processes.node_env`` with discovery forced onto localhost and the
  logs in a temporary folder; :func:`resolve_executable` is ``processes.executable_command``.
- :class:`NodeProcess` starts a node with its output in temporary files and stops it with
  SIGINT (then SIGKILL) on exit.
- :class:`RosContext` is a fresh rclpy Context on a given domain for the test's own nodes.
- :class:`Ros2Cli` runs the official ``ros2`` command as a user types it, with a daemon of the
  test's own (see its docstring for the daemon's discovery race).
- :func:`require_ros2_tools` skips a test module when the ROS 2 command line and launch tools
  are neither installed nor at hand in ``../shared/ros2-tools``.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Callable, Mapping, Sequence

from ptstab_ros import processes
from ptstab_ros.processes import executable_command as resolve_executable
from ptstab_ros.processes import PACKAGE, package_prefix

__all__ = ['PACKAGE', 'NodeProcess', 'Ros2Cli', 'RosContext', 'allocate_domain_id', 'child_env',
           'package_prefix', 'release_domain_id', 'require_ros2_tools', 'resolve_executable',
           'ros2_env', 'run_node']

REPO = Path(__file__).resolve().parent.parent
# Domain 0 is everyone's default and 40..60 are kept for manual experiments.
DOMAIN_IDS = [d for d in range(1, 102) if not 40 <= d <= 60]
# The official Jazzy ros2cli/launch wheels; `make venv` installs them when the folder exists.
ROS2_TOOLS = REPO.parent / 'shared' / 'ros2-tools'
_held_locks: dict[int, int] = {}


def allocate_domain_id() -> int:
    """Return a ROS_DOMAIN_ID held exclusively by this process until :func:`release_domain_id`."""
    start = os.getpid() % len(DOMAIN_IDS)
    order = DOMAIN_IDS[start:] + DOMAIN_IDS[:start]
    try:
        domain, fd = processes.allocate_domain([d for d in order if d not in _held_locks])
    except ValueError:
        raise RuntimeError(f'all {len(DOMAIN_IDS)} test ROS domain ids are in use') from None
    _held_locks[domain] = fd
    return domain


def require_ros2_tools() -> None:
    """
    Skip the calling test module unless ros2cli and launch are importable.

    Where ``../shared/ros2-tools`` exists they must be installed (``make venv`` does it), so a
    missing install fails instead of skipping.
    """
    import importlib.util

    import pytest
    missing = [m for m in ('ros2cli', 'launch', 'launch_ros', 'launch_pytest')
               if importlib.util.find_spec(m) is None]
    if not missing:
        return
    if ROS2_TOOLS.is_dir():
        pytest.fail(f"{', '.join(missing)} not installed although {ROS2_TOOLS} exists: "
                    'run `make venv`', pytrace=False)
    pytest.skip(f'needs the ROS 2 command line and launch tools ({", ".join(missing)}): '
                f'not installed and no {ROS2_TOOLS}', allow_module_level=True)


def ros2_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """:func:`child_env` for the ``ros2`` command: the venv's bin first on PATH."""
    env = child_env(domain_id, extra)
    env['PATH'] = os.pathsep.join([str(Path(sys.prefix) / 'bin'), env.get('PATH', '')])
    return env


class Ros2Cli:
    """
    The official ``ros2`` command on a test's domain, with a daemon of this test's own.

    ros2cli verbs ask the daemon, which answers from its own DDS discovery: until it has
    matched a node and the node's services, ``ros2 param``/``ros2 lifecycle`` print
    "Node not found" and do nothing. The first command of a domain starts the daemon and
    answers from a fresh node of its own; and on a loaded host a verb has said
    "Node not found" right after a read through the daemon had found the node. A user
    retypes the command; :meth:`run` does the same while the output is that message (at
    most `NOT_FOUND_RETRIES` times, 0.5 s apart), and returns the first other answer.

    A command that calls a service can wait forever: rmw_fastrtps sends a response only if
    the client's response reader has matched within 100 ms, otherwise it drops it ("client
    will not receive response", ros2/rmw_fastrtps#706, PR #467), and ros2cli's client waits
    on (seen on loaded hosts for ``ros2 lifecycle get``/``set`` and ``ros2 param get``).
    ros2cli waits for the service before it calls, so its request arrives; what is lost is
    an answer, and ``ros2 lifecycle set`` asks for the available transitions first, so a
    lost answer to that leaves the transition undone. On a loaded 2-core host one command
    in a run has hung three times in a row. A user stops such a command after a while and
    types it again, or, for a command that changes something, first looks whether it took
    effect: :meth:`run` stops a command after `HANG_TIMEOUT` and retypes it (at most
    `HANG_RETRIES` times) unless its `applied` says the change is there. A hung
    ``ros2 service call`` is taken as applied (its one request arrived; calling ~/start
    again would start another maneuver).

    On entry a daemon left on this domain id by an earlier test (domain ids are reused) is
    stopped and a fresh one started; on exit it is stopped.
    """

    NOT_FOUND = 'Node not found'
    NOT_FOUND_RETRIES = 40
    TIMEOUT = 60.0
    HANG_TIMEOUT = 10.0   # answered commands took 1.1-1.5 s each in the run that hung
    HANG_RETRIES = 6

    def __init__(self, env: Mapping[str, str], cwd: os.PathLike | str | None = None) -> None:
        self.env = dict(env)
        self.cwd = cwd
        self.exe = str(Path(sys.prefix) / 'bin' / 'ros2')

    def __enter__(self) -> 'Ros2Cli':
        self._daemon('stop')
        self._daemon('start')
        return self

    def __exit__(self, *exc: object) -> None:
        self._daemon('stop')

    def _daemon(self, verb: str) -> None:
        subprocess.run([self.exe, 'daemon', verb], env=self.env, cwd=self.cwd,
                       capture_output=True, timeout=self.TIMEOUT)

    def run_once(self, args: Sequence[str], timeout: float | None = None) -> tuple[int, str]:
        """Run ``ros2 *args`` once: (exit code, stdout + stderr); TimeoutExpired past `timeout`."""
        result = subprocess.run([self.exe, *args], env=self.env, cwd=self.cwd,
                                capture_output=True, text=True,
                                timeout=self.TIMEOUT if timeout is None else timeout)
        return result.returncode, result.stdout + result.stderr

    def run(self, args: Sequence[str],
            applied: Callable[[], bool] | None = None) -> tuple[int | None, str]:
        """
        Run ``ros2 *args`` as a user does: (exit code, output).

        Retyped while it says "Node not found", and when it has not answered in
        `HANG_TIMEOUT` (a lost response), unless `applied()` then says that its change is
        there: (None, a line saying so) in that case, as nothing was printed to check.
        """
        if applied is None and args[0] == 'service':   # its request arrived (above)
            def applied() -> bool:
                return True
        code: int | None = None
        output = ''
        hangs = 0
        for _ in range(self.NOT_FOUND_RETRIES):
            try:
                code, output = self.run_once(args, timeout=self.HANG_TIMEOUT)
            except subprocess.TimeoutExpired:
                hangs += 1
                if applied is not None and applied():
                    return None, f'ros2 {" ".join(args)}: no answer in {self.HANG_TIMEOUT:g} s; ' \
                        'its change is there'
                if hangs == self.HANG_RETRIES:
                    raise AssertionError(f'ros2 {" ".join(args)}: no answer in '
                                         f'{self.HANG_TIMEOUT:g} s, {hangs} times') from None
                continue
            if self.NOT_FOUND not in output:
                return code, output
            time.sleep(0.5)
        return code, output

    def wait_until_found(self, probe: Sequence[str], found: str) -> str:
        """Run the read-only `probe` until its output has `found`; return that output."""
        deadline = time.monotonic() + self.TIMEOUT
        output = ''
        while time.monotonic() < deadline:
            try:
                output = self.run_once(probe, timeout=self.HANG_TIMEOUT)[1]
            except subprocess.TimeoutExpired:   # a lost response (above): asked again
                continue
            if found in output:
                return output
            time.sleep(0.5)
        raise AssertionError(f'ros2 {" ".join(probe)} never printed {found!r}:\n{output}')


def release_domain_id(domain: int) -> None:
    """Give back an id from :func:`allocate_domain_id`."""
    fd = _held_locks.pop(domain, None)
    if fd is not None:
        os.close(fd)


def child_env(domain_id: int, extra: Mapping[str, str] | None = None,
              prefixes: Sequence[str | os.PathLike] = ()) -> dict[str, str]:
    """
    Environment for a node process: own domain, localhost-only discovery, ament prefixes.

    `prefixes` go first on AMENT_PREFIX_PATH; the venv (``sys.prefix``, where a pip
    install puts the ament index marker) always comes last.
    """
    env = processes.node_env(domain_id, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                                         **(extra or {})}, prefixes)
    env.setdefault('ROS_LOG_DIR', str(Path(tempfile.gettempdir()) / 'ptstab_ros_test_logs'))
    return env


class NodeProcess:
    """
    Context manager running a node process; SIGINT, wait, then SIGKILL on exit.

    Parameters
    ----------
    exe : str
        Executable name (resolved with :func:`resolve_executable`) or an explicit
        command list.
    args : sequence of str
        Arguments, e.g. ``['--ros-args', '-p', 'dt:=0.01']``.
    env : mapping
        Child environment, normally from :func:`child_env`.

    """

    def __init__(self, exe: str | Sequence[str], args: Sequence[str] = (),
                 env: Mapping[str, str] | None = None, stop_timeout: float = 10.0) -> None:
        self.env = dict(env) if env is not None else child_env(allocate_domain_id())
        self.cmd = (resolve_executable(exe, self.env) if isinstance(exe, str)
                    else list(exe)) + list(args)
        self.stop_timeout = stop_timeout
        self.proc: subprocess.Popen | None = None
        self._out = tempfile.TemporaryFile()
        self._err = tempfile.TemporaryFile()

    def __enter__(self) -> 'NodeProcess':
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdin=subprocess.DEVNULL,
                                     stdout=self._out, stderr=self._err)
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self._out.close()
        self._err.close()

    @property
    def returncode(self) -> int | None:
        assert self.proc is not None
        return self.proc.poll()

    def wait(self, timeout: float) -> int:
        """Exit code; raises subprocess.TimeoutExpired if it is still running."""
        assert self.proc is not None
        return self.proc.wait(timeout)

    def stop(self) -> int:
        """SIGINT, wait up to stop_timeout, then SIGKILL; returns the exit code."""
        assert self.proc is not None
        return processes.stop(self.proc, self.stop_timeout)

    @staticmethod
    def _read(f: 'tempfile._TemporaryFileWrapper') -> str:
        # pread: the child writes through the same open file description, so moving its
        # offset with seek/read while the child runs would make it overwrite its own output.
        fd = f.fileno()
        size = os.fstat(fd).st_size
        return os.pread(fd, size, 0).decode(errors='replace')

    def stdout(self) -> str:
        return self._read(self._out)

    def stderr(self) -> str:
        return self._read(self._err)

    def output(self) -> str:
        """Return stdout and stderr, for assertion messages."""
        return f'--- stdout\n{self.stdout()}--- stderr\n{self.stderr()}'


def run_node(exe: str, args: Sequence[str], env: Mapping[str, str],
             timeout: float = 30.0) -> subprocess.CompletedProcess:
    """Run a node to completion (for start-up errors and stop_time runs)."""
    return subprocess.run(resolve_executable(exe, env) + list(args), env=dict(env),
                          stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=timeout)


class RosContext:
    """A fresh rclpy Context on `domain_id` for a test's own nodes (shut down on exit)."""

    def __init__(self, domain_id: int) -> None:
        self.domain_id = domain_id
        self.nodes: list = []

    def __enter__(self) -> 'RosContext':
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        return self

    def node(self, name: str, **kwargs: object):
        """Return a node in this context, spun by :attr:`executor`."""
        from rclpy.node import Node
        node = Node(name, context=self.context, **kwargs)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def spin_until(self, predicate: Callable[[], bool], timeout: float,
                   until_exit: NodeProcess | None = None) -> bool:
        """Spin until predicate() (or, with `until_exit`, until that process ended)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            if until_exit is not None and until_exit.returncode is not None:
                return predicate()
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def __exit__(self, *exc: object) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        self.context.try_shutdown()
