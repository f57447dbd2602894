# SPDX-License-Identifier: Apache-2.0
"""
The controller on a robot's own interfaces: /joint_states in, Float64MultiArray commands out.

A stand-in robot (test/robot_standin.py: realtime, 100 Hz, joints j2, wheel, j1) against the
controller with ``state_joints``/``state_fields``/``command_topic``, recorded by the recorder;
the recording must pass ``ptstab check``.
"""
from __future__ import annotations

from pathlib import Path
import re

import pytest
from robot_run import check_robot_run, readme_robot_yaml, run_robot
from rosproc import NodeProcess, run_node

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration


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
