# SPDX-License-Identifier: Apache-2.0
"""
The controller on a robot's own interfaces: /joint_states in, Float64MultiArray commands out.

A stand-in robot (test/robot_standin.py: realtime, 100 Hz, joints j2, wheel, j1) against the
controller with ``state_joints``/``state_fields``/``command_topic``, recorded by the recorder;
the recording must pass ``ptstab check``.
"""
from __future__ import annotations

import json
from pathlib import Path
import re
import subprocess
import sys

import pytest
import rosproc
from rosproc import NodeProcess, run_node

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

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


@pytest.fixture
def robot_params(tmp_path: Path) -> Path:
    path = tmp_path / 'robot.yaml'
    path.write_text(readme_robot_yaml())
    return path


def test_loop_through_joint_states_and_a_forward_command_topic_passes_ptstab_check(
        node_env, robot_params, tmp_path):
    out = tmp_path / 'robot.mcap'
    params = ['--ros-args', '--params-file', str(robot_params)]
    with NodeProcess('recorder', params + ['-p', f'output:={out}',
                                           '-p', 'stop_on_plant_exit:=false'], node_env) as rec, \
            NodeProcess('controller', params, node_env) as ctl:
        run_robot(node_env)
        assert ctl.stop() == 0, ctl.output()
        assert rec.stop() == 0, rec.output()
        summary = re.search(r'controller summary: .*', ctl.stderr()).group(0)
    # The tick without j1 was dropped and counted; the wheel never mattered.
    assert 'dropped_joints=1 ' in summary, summary
    check_robot_run(out, node_env)


@pytest.mark.parametrize('params, match', [
    (['state_joints:=[j1, j1, j2]'], r'state_joints must name n = 4 joints'),
    (['state_fields:=[position, speed, position, velocity]'], r'speed is not one of position'),
    (['state_fields:=[position, position, position, velocity]'], r'j1.position used twice'),
], ids=['too_few_joints', 'unknown_field', 'same_joint_field_twice'])
def test_bad_robot_interface_exits_2_with_one_line(node_env, robot_params, params, match):
    args = ['--ros-args', '--params-file', str(robot_params)]
    for p in params:
        args += ['-p', p]
    result = run_node('controller', args, node_env, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('controller: invalid parameter: '), lines
    assert re.search(match, lines[0]), lines[0]
