"""Starting the package's nodes as processes, the way `ros2 run` finds them (demo, replay)."""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Mapping

__all__ = ["MODULES", "executable_command", "node_env", "allocate_domain", "stop"]

PACKAGE = "ptstab_ros"
# console script -> module with main(), for a checkout that is not installed
MODULES = {"controller": "ptstab_ros.controller_node", "plant": "plant_sim.plant_node",
           "recorder": "ptstab_ros.recorder", "ptstab": "ptstab_ros.cli"}
_LOCK_DIR = Path(tempfile.gettempdir()) / "ptstab_ros_domain_locks"


def node_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a node: its own domain, discovery kept on this machine unless the user
    chose otherwise, the venv as an ament prefix (a pip install puts the index there)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    paths = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(dict.fromkeys(paths + [sys.prefix]))
    if extra:
        env.update(extra)
    return env


def executable_command(exe: str, env: Mapping[str, str]) -> list[str]:
    """``<prefix>/lib/ptstab_ros/<exe>`` of the package in the ament index (what `ros2 run
    ptstab_ros <exe>` runs), else this interpreter on the module (an uninstalled checkout)."""
    try:
        from unittest import mock

        from ament_index_python.packages import get_package_prefix
        with mock.patch.dict(os.environ, {"AMENT_PREFIX_PATH": env.get("AMENT_PREFIX_PATH", "")}):
            prefix = get_package_prefix(PACKAGE)
        path = Path(prefix) / "lib" / PACKAGE / exe
        if os.access(path, os.X_OK):
            return [str(path)]
    except (ImportError, LookupError, OSError):  # not installed: no ament index entry
        pass
    return [sys.executable, "-m", MODULES[exe]]


def allocate_domain(ids: range) -> tuple[int, int]:
    """A ROS_DOMAIN_ID from `ids` that no other run holds, and its lock fd (keep it open)."""
    _LOCK_DIR.mkdir(exist_ok=True)
    for domain in ids:
        fd = os.open(_LOCK_DIR / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return domain, fd
    raise ValueError(f"no free ROS domain id in {ids.start}..{ids.stop - 1}")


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
