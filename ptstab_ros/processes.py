# SPDX-License-Identifier: Apache-2.0
"""Starting the package's nodes as processes, the way `ros2 run` finds them (demo, replay)."""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
from typing import Iterable, Mapping, Sequence

__all__ = ['MODULES', 'allocate_domain', 'executable_command', 'node_env', 'package_prefix',
           'stop']

PACKAGE = 'ptstab_ros'
# console script -> module with main(), for a checkout that is not installed
MODULES = {'controller': 'ptstab_ros.controller_node', 'plant': 'plant_sim.plant_node',
           'recorder': 'ptstab_ros.recorder', 'ptstab': 'ptstab_ros.cli'}
_LOCK_DIR = Path(tempfile.gettempdir()) / 'ptstab_ros_domain_locks'


def node_env(domain_id: int, extra: Mapping[str, str] | None = None,
             prefixes: Sequence[str | os.PathLike[str]] = ()) -> dict[str, str]:
    """
    Environment for a node.

    its own domain, discovery kept on this machine unless the user chose otherwise, `prefixes` and
    then the venv as ament prefixes (a pip install puts the index there); `extra` last.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    paths = [str(p) for p in prefixes]
    paths += [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(dict.fromkeys(paths + [sys.prefix]))
    if extra:
        env.update(extra)
    return env


def package_prefix(env: Mapping[str, str]) -> str | None:
    """Return the ament index prefix of ptstab_ros under ``env['AMENT_PREFIX_PATH']``, or None."""
    try:
        from ament_index_python.packages import get_package_prefix
        from ament_index_python.search_paths import AMENT_PREFIX_PATH_ENV_VAR
    except ImportError:  # no ament index at all: not installed as a ROS package
        return None
    saved = os.environ.get(AMENT_PREFIX_PATH_ENV_VAR)
    os.environ[AMENT_PREFIX_PATH_ENV_VAR] = env.get('AMENT_PREFIX_PATH', '')
    try:
        return get_package_prefix(PACKAGE)
    except (LookupError, OSError):  # no index entry under these prefixes
        return None
    finally:
        if saved is None:
            del os.environ[AMENT_PREFIX_PATH_ENV_VAR]
        else:
            os.environ[AMENT_PREFIX_PATH_ENV_VAR] = saved


def executable_command(exe: str, env: Mapping[str, str]) -> list[str]:
    """
    Return what `ros2 run ptstab_ros <exe>` runs.

    ``<prefix>/lib/ptstab_ros/<exe>`` of the package in the ament index; else ``<venv>/bin/<exe>``
    (a plain pip install); else this interpreter on the module (an uninstalled checkout).
    """
    prefix = package_prefix(env)
    candidates = [Path(prefix) / 'lib' / PACKAGE / exe] if prefix is not None else []
    candidates.append(Path(sys.prefix) / 'bin' / exe)
    for path in candidates:
        if os.access(path, os.X_OK):
            return [str(path)]
    return [sys.executable, '-m', MODULES[exe]]


def allocate_domain(ids: Iterable[int]) -> tuple[int, int]:
    """
    Return a ROS_DOMAIN_ID from `ids` that no other run holds, and its lock fd.

    (keep it open).
    """
    _LOCK_DIR.mkdir(exist_ok=True)
    for domain in ids:
        fd = os.open(_LOCK_DIR / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return domain, fd
    raise ValueError(f'no free ROS domain id in {_describe(ids)}')


def _describe(ids: Iterable[int]) -> str:
    if isinstance(ids, range):
        return f'{ids.start}..{ids.stop - 1}'
    return f'the {len(list(ids))} ids given'


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT (an orderly shutdown of an rclpy node), SIGKILL after `timeout` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode
