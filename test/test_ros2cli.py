# SPDX-License-Identifier: Apache-2.0
"""
Every ``ros2 ...`` command in README, run with the real ros2cli against real nodes.

The commands are read from README's code blocks. A command's comment may quote what it prints
("..."): each quoted text must be in its output. The commands run as a user types them, with
the ros2cli daemon: with ``--no-daemon`` a verb's fresh node looks up the target before
discovery has matched it and answers "Node not found" (seen here with ``ros2 param get``).
Each test has a daemon of its own (``rosproc.Ros2Cli``), and a command that says
"Node not found" is retyped, as a user would.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import shlex
import signal
import subprocess
import sys
import time
from typing import Callable

import pytest
import rosproc

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

rosproc.require_ros2_tools()

README = rosproc.REPO / 'README.md'
# The paper example's run takes 65 s; the README's commands run with the 14-s scenario.
SHORT_SCENARIO = 'double_integrators.yaml'
COMMAND_TIMEOUT = 60.0


def readme_blocks() -> list[list[tuple[str, str]]]:
    """Per README code block with ``ros2`` commands: (command, comment) of each such line."""
    blocks = []
    for block in re.findall(r'^```[a-z]*\n(.*?)^```', README.read_text(), re.S | re.M):
        commands = []
        for line in block.splitlines():
            if line.startswith('ros2 '):
                command, _, comment = line.partition('  #')
                commands.append((command.strip(), comment.strip()))
        if commands:
            blocks.append(commands)
    return blocks


def block(first: str) -> list[tuple[str, str]]:
    """Return the README code block with a command that starts with `first`."""
    found = [b for b in readme_blocks() if any(c.startswith(first) for c, _ in b)]
    assert len(found) == 1, f'README should have one code block with {first!r}'
    return found[0]


# The code blocks, each by a command in it, that the tests below run.
WORKSPACE = 'ros2 run ptstab_ros recorder --ros-args --params-file $CFG'
ROBOT = 'ros2 run ptstab_ros recorder --ros-args --params-file robot.yaml'
LAUNCH = 'ros2 launch '
PARAMETERS = 'ros2 param set '
LIFECYCLE = 'ros2 lifecycle '


def quoted(comment: str) -> list[str]:
    return re.findall(r'"([^"]*)"', comment)


def argv(command: str, cfg: str) -> list[str]:
    words = shlex.split(command.replace('$CFG', cfg))
    return [str(Path(sys.prefix) / 'bin' / 'ros2')] + words[1:]


@pytest.fixture
def env(domain_id: int, tmp_path: Path):
    env = rosproc.ros2_env(domain_id, {'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    with rosproc.Ros2Cli(env, tmp_path):
        yield env


class Session:
    """A long-running command in its own process group (Ctrl-C signals the whole group)."""

    def __init__(self, cmd: list[str], env: dict[str, str], cwd: Path) -> None:
        self.log = cwd / f'{Path(cmd[0]).name}-{len(list(cwd.glob("*.log")))}.log'
        self._file = self.log.open('w')
        self.proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                     stdout=self._file, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def output(self) -> str:
        return self.log.read_text()

    def ctrl_c(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        finally:
            self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self._file.close()


def run(command: str, cfg: str, env: dict[str, str], cwd: Path,
        applied: Callable[[], bool] | None = None) -> str | None:
    """
    Run a README command as a user does (``rosproc.Ros2Cli.run``): its output.

    Retyped while it says "Node not found" or when it hangs (a lost service response);
    None when it hung and `applied()` says its change is there (nothing printed to check;
    a hung ``ros2 service call`` always is).
    """
    code, output = rosproc.Ros2Cli(env, cwd).run(argv(command, cfg)[1:], applied)
    if code is None:
        print(output)
        return None
    assert 'Traceback' not in output, f'{command}\n{output}'
    return output


def check_quoted(command: str, comment: str, output: str | None) -> None:
    if output is None:   # it hung and its change is there: nothing printed to check
        return
    for text in quoted(comment):
        assert text in output, f'{command}: README quotes {text!r}, it printed\n{output}'


def cfg_path(env: dict[str, str], scenario: str = SHORT_SCENARIO) -> str:
    """Return README's CFG line, evaluated by bash, with `scenario` for the paper example."""
    line = next(line for line in README.read_text().splitlines() if line.startswith('CFG=$('))
    script = line.replace('paper_example.yaml', scenario) + '\necho "$CFG"'
    result = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True,
                            timeout=COMMAND_TIMEOUT)
    assert result.returncode == 0, result.stderr
    path = result.stdout.strip()
    assert Path(path).is_file(), path
    return path


def test_every_readme_ros2_command_is_run_by_a_test():
    tested = [block(first) for first in (WORKSPACE, LAUNCH, PARAMETERS, LIFECYCLE, ROBOT)]
    untested = [b for b in readme_blocks() if b not in tested]
    assert not untested, f'README code blocks no test runs: {untested}'


def test_cfg_line_finds_the_installed_parameter_files(env):
    assert cfg_path(env, 'paper_example.yaml').startswith(sys.prefix)
    assert Path(cfg_path(env)).read_text() == (rosproc.REPO / 'config' / SHORT_SCENARIO
                                               ).read_text(), 'run `make venv`'


def test_readme_ros2_run_commands_make_a_run_that_ptstab_check_accepts(env, tmp_path):
    cfg = cfg_path(env)
    runs = block(WORKSPACE)
    assert [c.split()[3] for c, _ in runs] == ['recorder', 'controller', 'plant']
    sessions = {}
    try:
        # One terminal after the other, as a user does: the plant last, once the recorder has
        # matched the controller. Started together, the fast lockstep run (7000 steps in 4 s)
        # can outrun a late DDS match of the recorder (once in CI: 82 states missing).
        for command, _ in runs:
            name = command.split()[3]
            if name == 'plant':
                wait_for_recorder(env, sessions['recorder'])
            sessions[name] = Session(argv(command, cfg), env, tmp_path)
        assert sessions['plant'].proc.wait(120) == 0, sessions['plant'].output()
        recorder = sessions['recorder']
        assert recorder.proc.wait(30) == 0, recorder.output()
        assert sessions['controller'].ctrl_c() == 0, sessions['controller'].output()
    finally:
        for session in sessions.values():
            session.close()
    check = subprocess.run(rosproc.resolve_executable('ptstab', env) + ['check', 'run.mcap'],
                           env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr
    assert 'all claims hold: yes' in check.stdout


def test_readme_ros2_launch_command_ends_with_a_run_that_ptstab_check_accepts(env, tmp_path):
    (command, _), = block(LAUNCH)
    result = subprocess.run(argv(command, cfg_path(env)), env=env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count('process has finished cleanly') == 3, result.stdout
    check = subprocess.run(rosproc.resolve_executable('ptstab', env) + ['check', 'run.mcap'],
                           env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr


def wait_for_recorder(env: dict[str, str], recorder: Session) -> None:
    """Until the recorder subscribes to the controller's topics (it does once it sees them)."""
    with rosproc.RosContext(int(env['ROS_DOMAIN_ID'])) as ros:
        watcher = ros.node('watcher')
        ok = ros.spin_until(lambda: all(watcher.count_subscribers(t) >= 1
                                        for t in ('/input', '/status', '/design')),
                            COMMAND_TIMEOUT)
        assert ok and recorder.proc.poll() is None, recorder.output()


def wait_for_node(name: str, env: dict[str, str], cwd: Path, session: Session,
                  lister: str = 'ros2 node list', service: str = 'get_parameters',
                  probe: str | None = None) -> None:
    """
    Until `lister` names the node, `service` is discovered and `probe` finds the node.

    `probe` is a read-only command; found means it no longer says "Node not found".

    A node is discovered before its services are: ``ros2 param``/``ros2 lifecycle`` verbs
    look the node up by its services (ros2lifecycle's get_node_names keeps only nodes with
    a visible ``get_state``), and in a full run of this file ``ros2 lifecycle get`` said
    "Node not found" right after ``ros2 node list`` (and once ``ros2 lifecycle nodes``) had
    listed the node.
    """
    deadline = time.monotonic() + COMMAND_TIMEOUT
    while time.monotonic() < deadline:
        assert session.proc.poll() is None, session.output()
        if name in run(lister, '', env, cwd).split() \
                and f'{name}/{service}' in run('ros2 service list', '', env, cwd).split() \
                and (probe is None or 'Node not found' not in run(probe, '', env, cwd)):
            return
        time.sleep(0.5)
    raise AssertionError(f'{name} (with {name}/{service}) not in `{lister}`\n'
                         f'{session.output()}')


def test_readme_parameter_service_and_topic_commands_print_what_readme_quotes(env, tmp_path):
    (run_controller, _), = [(c, m) for c, m in block(WORKSPACE) if 'controller' in c]
    controller = Session(argv(run_controller, str(rosproc.REPO / 'config' / 'paper_example.yaml')),
                         env, tmp_path)
    try:
        wait_for_node('/controller', env, tmp_path, controller)
        for command, comment in block(PARAMETERS):
            check_quoted(command, comment, run(command, '', env, tmp_path))
        # The commands acted on the node: the refused T kept the old value.
        assert 'Double value is: 0.0' in run('ros2 param get /controller T', '', env, tmp_path)
        assert 'Double value is: 2.0' in run('ros2 param get /controller D', '', env, tmp_path)
        assert controller.ctrl_c() == 0, controller.output()
    finally:
        controller.close()


# What a transition leaves the node in (the lifecycle's primary states).
TRANSITION_TARGET = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
                     'cleanup': 'unconfigured'}


def lifecycle_set(command: str, env: dict[str, str], cwd: Path,
                  session: Session) -> str | None:
    """
    Run a README ``ros2 lifecycle set``: its output, None if it hung after the transition.

    A hung ``set`` (a lost response, ``rosproc.Ros2Cli``) is typed again only if the node is
    not in the transition's target state (``ros2 lifecycle get``; shutdown: the node exited).
    """
    transition = command.split()[-1]
    if transition == 'shutdown':
        def applied() -> bool:
            return session.proc.poll() is not None
    else:
        def applied() -> bool:
            state = run('ros2 lifecycle get /controller', '', env, cwd) or ''
            return state.startswith(TRANSITION_TARGET[transition] + ' [')
    return run(command, '', env, cwd, applied)


def test_readme_lifecycle_commands_print_what_readme_quotes(env, tmp_path):
    (run_controller, _), *commands = block(LIFECYCLE)
    assert run_controller.startswith('ros2 run ptstab_ros controller')
    assert 'autostart:=false' in run_controller
    assert commands[-1][0] == 'ros2 lifecycle set /controller shutdown'
    assert {c.split()[-1] for c, _ in commands if c.startswith('ros2 lifecycle set ')} \
        == set(TRANSITION_TARGET) | {'shutdown'}
    controller = Session(argv(run_controller, cfg_path(env)), env, tmp_path)
    try:
        wait_for_node('/controller', env, tmp_path, controller,
                      lister='ros2 lifecycle nodes', service='get_state',
                      probe='ros2 lifecycle get /controller')
        answered = 0
        for command, comment in commands:
            if command.startswith('ros2 lifecycle set '):
                output = lifecycle_set(command, env, tmp_path, controller)
            else:
                output = run(command, '', env, tmp_path)
            check_quoted(command, comment, output)
            answered += output is not None
        # A lost response (one command of a run, when seen) leaves most commands answered,
        # and each answer printed what README quotes; every get answered in the end.
        assert answered >= len(commands) - 2, answered
        assert controller.proc.wait(30) == 0, controller.output()
        assert 'shut down from unconfigured' in controller.output()
    finally:
        controller.close()


def test_readme_robot_commands_against_a_stand_in_robot(env, tmp_path):
    from robot_run import check_robot_run, readme_robot_yaml, run_robot
    (tmp_path / 'robot.yaml').write_text(readme_robot_yaml())
    commands = block(ROBOT)
    assert [c.split()[3] for c, _ in commands] == ['recorder', 'controller']
    sessions = [Session(argv(c, ''), env, tmp_path) for c, _ in commands]
    try:
        run_robot(env)
        for session in reversed(sessions):
            assert session.ctrl_c() == 0, session.output()
    finally:
        for session in sessions:
            session.close()
    check_robot_run(tmp_path / 'robot.mcap', env)
