# SPDX-License-Identifier: Apache-2.0
"""
launch/closed_loop.launch.py: the loop started by launch ends by itself, or on Ctrl-C, cleanly.

A launch_pytest test includes the launch file (of the working tree) and checks every process's
exit code and the recording; the others run ``ros2 launch`` as a user does.
"""
from __future__ import annotations

import asyncio
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
import rosproc
import yaml

rosproc.require_ros2_tools()

# The launch imports come after rosproc on purpose: they need the check above.
import launch  # noqa: E402, I100
from launch.actions import IncludeLaunchDescription, RegisterEventHandler  # noqa: E402
from launch.event_handlers import OnProcessExit  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
import launch_pytest  # noqa: E402

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

LAUNCH_FILE = rosproc.REPO / 'launch' / 'closed_loop.launch.py'
# Two decoupled double integrators (T = 13 s), lockstep at 4 ms (the file's 2 ms halved: what
# is checked, the launch and its ending, does not depend on the rate; `ptstab check` holds
# there, as in test_live_changes.py): 3500 steps, a few seconds.
DOUBLE_INTEGRATORS = rosproc.REPO / 'config' / 'double_integrators.yaml'
LAUNCH_DT = 0.004
STOP_TIME = yaml.safe_load(DOUBLE_INTEGRATORS.read_text())['/**']['ros__parameters'][
    'stop_time']
RUN_TIMEOUT = 180.0
NODES = ('plant', 'controller', 'recorder')


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    path = tmp_path / 'double_integrators.yaml'
    text = DOUBLE_INTEGRATORS.read_text()
    assert '    dt: 0.002\n' in text
    path.write_text(text.replace('    dt: 0.002\n', f'    dt: {LAUNCH_DT}\n'))
    return path


def ptstab_check(mcap: Path, env: dict[str, str]) -> dict:
    result = subprocess.run(rosproc.resolve_executable('ptstab', env) + ['check', '--json',
                                                                         str(mcap)],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout)


# ------------------------------------------------------------------ launch_pytest
@pytest.fixture
def launch_env(domain_id: int, tmp_path: Path, monkeypatch) -> dict[str, str]:
    """
    Return this process's environment as the launched nodes get it.

    (launch passes os.environ).
    """
    env = rosproc.child_env(domain_id, {'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR',
                 'AMENT_PREFIX_PATH', 'PYTHONUNBUFFERED'):
        monkeypatch.setenv(name, env[name])
    return env


@pytest.fixture
def exits() -> dict[str, int]:
    return {}


@launch_pytest.fixture
def closed_loop(launch_env, params_file, tmp_path, exits):
    def record_exit(event, _context):
        # process names are the executable and a counter: plant-1, ...
        exits[event.action.name.rsplit('-', 1)[0]] = event.returncode

    return launch.LaunchDescription([
        RegisterEventHandler(OnProcessExit(on_exit=record_exit)),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(str(LAUNCH_FILE)),
            launch_arguments={'params_file': str(params_file),
                              'output': str(tmp_path / 'out' / 'run.mcap')}.items()),
        launch_pytest.actions.ReadyToTest(),
    ])


@pytest.mark.launch(fixture=closed_loop)
async def test_launch_ends_when_the_plant_finishes(launch_service, exits, tmp_path, launch_env):
    started = time.monotonic()
    rc = await asyncio.wait_for(asyncio.shield(launch_service.task), RUN_TIMEOUT)
    assert rc == 0
    assert exits == dict.fromkeys(NODES, 0)
    report = ptstab_check(tmp_path / 'out' / 'run.mcap', launch_env)
    assert report['all_hold'] is True, report
    assert report['samples']['states'] == round(STOP_TIME / LAUNCH_DT) + 1, report
    print(f'launch ended by itself after {time.monotonic() - started:.1f} s')


# ------------------------------------------------------------------ ros2 launch
def ros2_launch(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.Popen:
    # A session of its own: Ctrl-C in a terminal signals the whole foreground process group.
    return subprocess.Popen([str(Path(sys.prefix) / 'bin' / 'ros2'), 'launch', 'ptstab_ros',
                             'closed_loop.launch.py', *args], env=env, cwd=cwd,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


@pytest.fixture
def cli_env(domain_id: int, tmp_path: Path) -> dict[str, str]:
    return rosproc.ros2_env(domain_id, {'ROS_LOG_DIR': str(tmp_path / 'ros_log')})


def test_installed_launch_file_is_the_working_tree():
    from ament_index_python.packages import get_package_share_directory
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('AMENT_PREFIX_PATH', sys.prefix)
        installed = Path(get_package_share_directory('ptstab_ros')) / 'launch' / LAUNCH_FILE.name
    assert installed.read_text() == LAUNCH_FILE.read_text(), 'run `make venv`'


# The lines that say the realtime loop runs and reaches the recorder's file.
RUNNING = ('maneuver 1 starts', 'design record 1 stored', 'first /state message recorded')


def finished_cleanly(output: str) -> set[str]:
    return {name for name in NODES
            if any(line.startswith(f'[INFO] [{name}-') and 'process has finished cleanly' in line
                   for line in output.splitlines())}


def test_ros2_launch_ends_on_ctrl_c_with_every_process_exiting_0(cli_env, params_file, tmp_path):
    from ptstab_ros.mcap_reader import read_run
    out = tmp_path / 'run.mcap'
    with ros2_launch([f'params_file:={params_file}', f'output:={out}',
                      'mode:=realtime'], cli_env, tmp_path) as proc:
        # Realtime runs on the wall clock: stop it a few seconds in, well before stop_time.
        # The file must hold a design and states: read on until the loop runs and the recorder
        # says it stored the design record and its first state (DDS matched it with the
        # controller 2 s and more after the start here under load, and once with the plant
        # later than 1 s after the design: a file without states; a subscription in the graph
        # is not a match).
        deadline = time.monotonic() + 60
        lines = []
        seen: set[str] = set()
        for line in proc.stdout:
            lines.append(line)
            seen.update(key for key in RUNNING if key in line)
            if len(seen) == len(RUNNING) or time.monotonic() > deadline:
                break
        assert len(seen) == len(RUNNING), ''.join(lines)
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    output = ''.join(lines) + rest
    assert proc.returncode == 0, output
    assert finished_cleanly(output) == set(NODES), output
    assert 'realtime plant' in output, output
    assert 'Traceback' not in output, output
    run = read_run(out)
    assert not run.truncated
    assert run.counts()['/state'] > 100, output


def test_ros2_launch_ends_at_once_when_the_controller_refuses_its_design(cli_env, params_file,
                                                                         tmp_path):
    params_file.write_text(DOUBLE_INTEGRATORS.read_text() + '    T: 1.0\n')
    started = time.monotonic()
    with ros2_launch([f'params_file:={params_file}', f'output:={tmp_path / "run.mcap"}'],
                     cli_env, tmp_path) as proc:
        output, _ = proc.communicate(timeout=60)
    assert 'controller: invalid design: T = 1 is below the certified bound' in output, output
    assert '[controller-2]: process has died' in output, output
    assert finished_cleanly(output) == {'plant', 'recorder'}, output
    assert time.monotonic() - started < 30, output
