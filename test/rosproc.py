"""Helpers for tests that run real node processes over DDS (shared by all test modules).

- :func:`child_env` and :func:`resolve_executable` find an executable the way ``ros2 run``
  does (``<prefix>/lib/ptstab_ros/<exe>`` of the package prefix in the ament index), with
  fall-backs for a pip install into the venv (``<venv>/bin/<exe>``) and for an uninstalled
  checkout (``python -c 'from module import main; ...'``).
- :func:`allocate_domain_id` hands out a ROS_DOMAIN_ID that no other test of this or of a
  parallel pytest run holds (an exclusive lock file per id).
- :class:`NodeProcess` starts a node with its output in temporary files and stops it with
  SIGINT (then SIGKILL) on exit.
- :class:`RosContext` is a fresh rclpy Context on a given domain for the test's own nodes.
- :func:`require_ros2_tools` skips a test module when the ROS 2 command line and launch tools
  are neither installed nor at hand in ``../shared/ros2-tools``.
"""
from __future__ import annotations

import fcntl
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence
from unittest import mock

PACKAGE = 'ptstab_ros'
REPO = Path(__file__).resolve().parent.parent
# Domain 0 is everyone's default and 40..60 are kept for manual experiments.
DOMAIN_IDS = [d for d in range(1, 102) if not 40 <= d <= 60]
_LOCK_DIR = Path(tempfile.gettempdir()) / 'ptstab_ros_domain_locks'
# The official Jazzy ros2cli/launch wheels; `make venv` installs them when the folder exists.
ROS2_TOOLS = REPO.parent / 'shared' / 'ros2-tools'
_held_locks: dict[int, int] = {}


def allocate_domain_id() -> int:
    """A ROS_DOMAIN_ID held exclusively by this process until :func:`release_domain_id`."""
    _LOCK_DIR.mkdir(exist_ok=True)
    start = os.getpid() % len(DOMAIN_IDS)
    for i in range(len(DOMAIN_IDS)):
        domain = DOMAIN_IDS[(start + i) % len(DOMAIN_IDS)]
        if domain in _held_locks:
            continue
        fd = os.open(_LOCK_DIR / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held_locks[domain] = fd
        return domain
    raise RuntimeError(f'all {len(DOMAIN_IDS)} test ROS domain ids are in use')


def require_ros2_tools() -> None:
    """Skip the calling test module unless ros2cli and launch are importable.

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


def release_domain_id(domain: int) -> None:
    """Give back an id from :func:`allocate_domain_id`."""
    fd = _held_locks.pop(domain, None)
    if fd is not None:
        os.close(fd)


def child_env(domain_id: int, extra: Mapping[str, str] | None = None,
              prefixes: Sequence[str | os.PathLike] = ()) -> dict[str, str]:
    """Environment for a node process: own domain, localhost-only discovery, ament prefixes.

    `prefixes` go first on AMENT_PREFIX_PATH; the venv (``sys.prefix``, where a pip
    install puts the ament index marker) always comes last.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_LOG_DIR', str(Path(tempfile.gettempdir()) / 'ptstab_ros_test_logs'))
    env['PYTHONUNBUFFERED'] = '1'
    paths = [str(p) for p in prefixes]
    paths += [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    paths.append(sys.prefix)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(dict.fromkeys(paths))
    if extra:
        env.update(extra)
    return env


def package_prefix(env: Mapping[str, str]) -> str | None:
    """The ament index prefix of ptstab_ros under ``env['AMENT_PREFIX_PATH']``, or None."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    with mock.patch.dict(os.environ, {'AMENT_PREFIX_PATH': env.get('AMENT_PREFIX_PATH', '')}):
        try:
            return get_package_prefix(PACKAGE)
        except PackageNotFoundError:
            return None


def console_scripts() -> dict[str, str]:
    """Executable name -> 'module:function', from the installed metadata or setup.py."""
    from importlib.metadata import PackageNotFoundError, distribution
    try:
        return {ep.name: ep.value for ep in distribution(PACKAGE).entry_points
                if ep.group == 'console_scripts'}
    except PackageNotFoundError:
        text = (REPO / 'setup.py').read_text()
        return dict(re.findall(r"'(\w+) = ([\w.]+:\w+)'", text))


def resolve_executable(exe: str, env: Mapping[str, str]) -> list[str]:
    """Command line prefix that runs `exe` of ptstab_ros, like ``ros2 run ptstab_ros exe``.

    Order: ``<ament prefix>/lib/ptstab_ros/exe`` (colcon install, or the venv after
    ``make venv``), ``<venv>/bin/exe`` (plain pip install), the entry point run in this
    interpreter (checkout without install).
    """
    prefix = package_prefix(env)
    if prefix is not None:
        path = Path(prefix) / 'lib' / PACKAGE / exe
        if os.access(path, os.X_OK):
            return [str(path)]
    path = Path(sys.prefix) / 'bin' / exe
    if os.access(path, os.X_OK):
        return [str(path)]
    target = console_scripts().get(exe)
    if target is None:
        raise FileNotFoundError(f'no executable {exe!r} in package {PACKAGE}')
    module, func = target.split(':')
    return [sys.executable, '-c',
            f'import sys; from {module} import {func}; sys.exit({func}())']


class NodeProcess:
    """Context manager running a node process; SIGINT, wait, then SIGKILL on exit.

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
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(self.stop_timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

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
        """stdout and stderr, for assertion messages."""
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
        """A node in this context, spun by :attr:`executor`."""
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
