# SPDX-License-Identifier: Apache-2.0
"""
The stand-in robot's run for the tests (test_robot.py, test_ros2cli.py).

:data:`ROBOT` starts test/robot_standin.py (realtime, 100 Hz, joints j2, wheel, j1);
:func:`readme_robot_yaml` is README's worked robot parameter file; :func:`run_robot` runs the
robot to its end; :func:`check_robot_run` holds ``ptstab check`` of the recording to the claims.
"""
from __future__ import annotations

import json
from pathlib import Path
import re
import subprocess
import sys

import rosproc

ROBOT = [sys.executable, str(Path(__file__).resolve().parent / 'robot_standin.py')]
README = rosproc.REPO / 'README.md'


def readme_robot_yaml() -> str:
    """Return the parameter file of README's worked example (the yaml block with state_joints)."""
    blocks = [b for b in re.findall(r'^```yaml\n(.*?)^```', README.read_text(), re.S | re.M)
              if 'state_joints' in b]
    assert len(blocks) == 1, 'README should have one yaml block with state_joints'
    return blocks[0]


def run_robot(env: dict[str, str]) -> subprocess.CompletedProcess:
    """Return the stand-in robot at 100 Hz for 9 s of loop (T = 8 s), to its exit."""
    robot = subprocess.run(ROBOT + ['--ros-args', '-p', 'dt:=0.01', '-p', 'stop_time:=9.0'],
                           env=env, capture_output=True, text=True, timeout=120)
    assert robot.returncode == 0, robot.stderr
    assert 'malformed=0' in robot.stderr, robot.stderr
    assert int(re.search(r'ticks=(\d+)', robot.stderr).group(1)) >= 850, robot.stderr
    return robot


def check_robot_run(mcap: Path, env: dict[str, str]) -> dict:
    """`ptstab check` of the recording: converged, every input recomputed exactly."""
    check = subprocess.run(rosproc.resolve_executable('ptstab', env)
                           + ['check', '--json', str(mcap)],
                           env=env, capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr
    report = json.loads(check.stdout)
    assert report['all_hold'] is True, report
    assert report['convergence']['x_T_rel'] <= 1e-6, report
    assert report['samples']['states'] >= 850, report
    # Every input recomputed from its state, paired by the joint state's wall-clock stamp.
    assert report['recompute']['max_deviation'] <= 1e-12, report
    assert report['recompute']['recomputed'] == report['samples']['states'], report
    return report
