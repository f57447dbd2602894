# SPDX-License-Identifier: Apache-2.0
"""
Robustness: bad parameters, bad messages, stale state, process faults, the time after T.

Every test runs real node processes over DDS (localhost discovery, a private domain) and fails
if the behaviour it pins regresses. Figures worth keeping (stale detection latency, convergence
after a restart, counters) are printed; run with ``-s`` to see them.
"""
from __future__ import annotations

import math
from pathlib import Path
import re
import signal
import subprocess
import time
from typing import Any, Iterator, Sequence
import warnings

from bad_parameters import BAD_DESIGNS, RUNTIME_CASES, STARTUP_CASES, STARTUP_OVER_DDS
from conftest import PAPER_EXAMPLE
import numpy as np
from peers import (
    DOUBLE_INTEGRATOR,
    expected_input,
    make_design,
    no_traceback,
    NS,
    Peer,
    ros_args,
    stamp_of,
    STARTUP_TIMEOUT,
    wall_stamp_ns,
    write_params,
)
import pytest
import rosproc
from rosproc import NodeProcess

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

# ------------------------------------------------------------------ 1. bad design parameters
# (bad_parameters.py; every start-up case in process: test_controller_startup.py)


@pytest.fixture(scope='module')
def startup_results(tmp_path_factory) -> Iterator[dict[str, subprocess.CompletedProcess]]:
    """Run the executable on each STARTUP_OVER_DDS case at once (each is a ~1 s process)."""
    domain = rosproc.allocate_domain_id()
    env = rosproc.child_env(domain, {'ROS_LOG_DIR': str(tmp_path_factory.mktemp('log'))})
    cmd = rosproc.resolve_executable('controller', env)
    results: dict[str, subprocess.CompletedProcess] = {}
    durations: dict[str, float] = {}
    try:
        pending = list(STARTUP_OVER_DDS)
        while pending:
            batch, pending = pending[:4], pending[4:]
            began = time.monotonic()
            procs = {k: subprocess.Popen(cmd + ros_args(PAPER_EXAMPLE, *BAD_DESIGNS[k][0]),
                                         env=env, stdin=subprocess.DEVNULL, text=True,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                     for k in batch}
            for k, p in procs.items():
                try:
                    out, err = p.communicate(timeout=STARTUP_TIMEOUT)
                except subprocess.TimeoutExpired:
                    p.kill()
                    out, err = p.communicate()
                results[k] = subprocess.CompletedProcess(p.args, p.returncode, out, err)
                durations[k] = time.monotonic() - began
        slowest = max(durations, key=durations.get)
        print(f'\nstart-up: {len(results)} bad parameter sets, slowest {slowest} '
              f'{durations[slowest]:.1f} s')
        yield results
    finally:
        rosproc.release_domain_id(domain)


@pytest.mark.parametrize('case', STARTUP_OVER_DDS)
def test_bad_parameter_at_startup_exits_with_one_line(startup_results, case):
    result = startup_results[case]
    assert result.returncode != -signal.SIGKILL, \
        f'no exit within {STARTUP_TIMEOUT} s (killed); stderr so far: {result.stderr!r}'
    assert result.returncode == 2, result.stderr
    assert 'Traceback' not in result.stderr + result.stdout, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith('controller: invalid '), lines[0]
    assert re.search(BAD_DESIGNS[case][2], lines[0]), lines[0]


class RuntimeGroup:
    """One controller on the paper example for every run-time case, and its peer."""

    def __init__(self, proc: NodeProcess, peer: Peer, design) -> None:
        self.proc, self.peer, self.design = proc, peer, design
        self.x = np.array([0.3, -0.1, 0.2, -0.3])
        self.start_ns = 100 * NS
        self.k = 0

    def next_input(self) -> tuple[float, np.ndarray]:
        """Exchange the next state (t = k * 0.5 s) and return (t, u)."""
        self.k += 1
        t = 0.5 * self.k
        return t, self.peer.exchange(self.start_ns + round(t * NS), self.x)


@pytest.fixture(scope='module')
def runtime_group(tmp_path_factory, paper_design) -> Iterator[RuntimeGroup]:
    domain = rosproc.allocate_domain_id()
    env = rosproc.child_env(domain, {'ROS_LOG_DIR': str(tmp_path_factory.mktemp('log'))})
    try:
        # States come only between parameter calls: a long stale_timeout keeps the phase
        # 'running' however slowly a loaded machine serves the calls (staleness is tested
        # on its own below).
        with (
            NodeProcess('controller', ros_args(PAPER_EXAMPLE, 'stale_timeout:=60.0'), env) as proc,
            rosproc.RosContext(domain) as ros,
        ):
            peer = Peer(ros)
            peer.wait_ready(proc)
            group = RuntimeGroup(proc, peer, paper_design)
            u = peer.exchange(group.start_ns, group.x)      # the maneuver starts here, t = 0
            np.testing.assert_allclose(u, expected_input(paper_design, 0.0, group.x),
                                       rtol=0, atol=1e-12)
            yield group
            assert proc.returncode is None, proc.output()
            no_traceback(proc)
    finally:
        rosproc.release_domain_id(domain)


@pytest.mark.parametrize('case', RUNTIME_CASES)
def test_bad_parameter_at_run_time_is_refused_and_changes_nothing(runtime_group, case):
    g = runtime_group
    peer = g.peer
    name, value = BAD_DESIGNS[case][1]
    before = peer.get_parameter(name)
    designs = len(peer.designs)
    result = peer.set_parameter(name, value)
    assert not result.successful, f'{name} = {value!r} accepted'
    assert re.search(BAD_DESIGNS[case][2], result.reason), result.reason
    # The running design is untouched: the old law answers, no new design record, the
    # parameter still reads its old value, nothing pending.
    for _ in range(2):
        t, u = g.next_input()
        np.testing.assert_allclose(u, expected_input(g.design, t, g.x), rtol=0, atol=1e-12)
    peer.spin(0.05)
    assert len(peer.designs) == designs, peer.designs[designs:]
    after = peer.get_parameter(name)
    assert after == before or (isinstance(before, float) and math.isnan(before)
                               and math.isnan(after)), (before, after)


def test_run_time_refusals_leave_no_pending_design(runtime_group):
    g = runtime_group
    _, values = g.peer.wait_diagnostics(lambda v: True, timeout=5.0)
    assert values['design_pending'] == 'False', values
    assert values['maneuvers'] == '1' and values['phase'] == 'running', values
    assert float(values['gamma0']) == pytest.approx(g.design.gamma0, rel=1e-12)
    assert float(values['T']) == g.design.T
    assert g.peer.designs[-1]['gamma0'] == pytest.approx(g.design.gamma0, rel=1e-12)
    print(f'\nrun time: {len(RUNTIME_CASES)} bad parameter changes refused, '
          f'{g.k + 1} states answered with the unchanged law; start-up: '
          f'{len(STARTUP_OVER_DDS)} bad parameter sets exit 2 with one line (all '
          f'{len(STARTUP_CASES)} refused in process: test_controller_startup.py)')


# ------------------------------------------------------------------ 2. bad messages
@pytest.fixture
def paper_controller(node_env, ros) -> Iterator[tuple[NodeProcess, Peer]]:
    with NodeProcess('controller', ros_args(PAPER_EXAMPLE), node_env) as proc:
        peer = Peer(ros)
        peer.wait_ready(proc)
        yield proc, peer
        assert proc.returncode is None, proc.output()
        no_traceback(proc)


def test_bad_states_are_dropped_counted_and_never_give_nonfinite_input(paper_controller,
                                                                       paper_design):
    proc, peer = paper_controller
    x = np.array([0.1, -0.2, 0.3, -0.4])
    assert np.isfinite(peer.exchange(1 * NS, x)).all()
    bad_length = [[], [0.1], [0.1, 0.2, 0.3], [0.1, 0.2, 0.3, 0.4, 0.5], [0.0] * 100]
    nonfinite = [[math.nan, 0.0, 0.0, 0.0], [0.0, math.inf, 0.0, 0.0],
                 [0.0, 0.0, -math.inf, 0.0], [math.nan] * 4, [math.inf, -math.inf, 0.0, 0.0]]
    stamp = 2 * NS
    for state in bad_length + nonfinite:
        peer.send(stamp, state)
        stamp += NS
    u = peer.exchange(stamp, x)                   # the stamps of dropped states are free again
    np.testing.assert_allclose(u, expected_input(paper_design, (stamp - NS) / NS, x),
                               rtol=0, atol=1e-12)
    last = stamp
    backwards = [(last - NS, x), (NS, x), (0, x), (last, 2 * x), (last, -x)]
    for s, state in backwards:
        peer.send(s, state)
    # Overflowing states are finite: answered, but never with a non-finite input.
    huge = [[1e308, -1e308, 1e308, -1e308], [1e308] * 4, [-1e300, 1e300, 0.0, 0.0]]
    for state in huge:
        last += NS
        u = peer.exchange(last, state)
        assert np.isfinite(u).all() and np.all(np.abs(u) <= 1.0), (state, u)
    last += NS
    u = peer.exchange(last, x)
    np.testing.assert_allclose(u, expected_input(paper_design, (last - NS) / NS, x),
                               rtol=0, atol=1e-12)
    peer.spin(0.3)
    for s in range(2 * NS, 2 * NS + len(bad_length + nonfinite) * NS, NS):
        assert not peer.answers(s), f'a dropped state stamped {s} was answered'
    assert len(peer.answers(last - len(huge) * NS - NS)) == 1, 'backward/repeated answered'
    assert all(np.isfinite(m.effort).all() for _, m in peer.inputs)
    states = 1 + 1 + len(huge) + 1
    _, values = peer.wait_diagnostics(lambda v: v['states'] == str(states), timeout=5.0)
    assert values['dropped_length'] == str(len(bad_length)), values
    assert values['dropped_nonfinite'] == str(len(nonfinite)), values
    # Two of the backwards stamps repeat the last one with another state: dropped too.
    assert values['dropped_stamp'] == str(len(backwards)), values
    assert values['reanswered'] == '0', values
    assert values['inputs'] == str(states), values
    tried = len(bad_length) + len(nonfinite) + len(backwards) + len(huge)
    print(f'\nbad messages: {tried} tried ({len(bad_length)} wrong length, {len(nonfinite)} '
          f'non-finite, {len(backwards)} backward/repeated stamps, {len(huge)} overflowing); '
          f'non-finite law outputs replaced by 0: {values["nonfinite_inputs"]}')


# ------------------------------------------------------------------ 3. stale state (realtime)
def publish_paced(peer: Peer, rate: float, seconds: float, x: Sequence[float]) -> list[tuple]:
    """States stamped with the wall clock at `rate` Hz for `seconds`; [(send time, stamp)]."""
    period = 1.0 / rate
    sent = []
    start = time.monotonic()
    k = 0
    while (now := time.monotonic()) < start + seconds:
        if now >= start + k * period:
            stamp = wall_stamp_ns()
            peer.send(stamp, x)
            sent.append((time.monotonic(), stamp))
            k += 1
        peer.ros.executor.spin_once(timeout_sec=max(0.0, start + k * period - time.monotonic()))
    return sent


def test_stale_states_give_zero_input_and_stale_diagnostics_then_recover(paper_controller,
                                                                         paper_design):
    proc, peer = paper_controller
    stale_timeout = 0.5                                  # the default
    x = [0.2, -0.2, 0.2, -0.2]
    first = publish_paced(peer, 100.0, 1.0, x)
    pause_start = first[-1][0]
    _, values = peer.wait_diagnostics(lambda v: v['phase'] == 'stale', timeout=5.0)
    assert values['_level'] == 1 and values['_message'] == 'stale', values
    assert values['stale_events'] == '1', values
    peer.spin(max(0.0, pause_start + 2.0 - time.monotonic()))
    pause = time.monotonic() - pause_start
    second = publish_paced(peer, 100.0, 1.0, x)
    # Reports during the second burst say running again (after it, the next episode starts).
    _, values = peer.wait_diagnostics(lambda v: v['phase'] == 'running', timeout=5.0,
                                      since=second[0][0])
    # Not stale any more; WARN only for the rate: 100 Hz is far above what the continuous
    # design's frozen loop is stable at (eta = 5: dt <= 1.05 ms, docs/classes.md).
    assert values['stale_events'] == '1' and values['_message'].startswith('running: the'
                                                                           ' continuous'), values
    assert values['_level'] == 1 and float(values['frozen_loop_spectral_radius']) > 1.0, values

    stamps = {s for _, s in first + second}
    # The answer to the last state may arrive after the 'running' report (seen on a slow host).
    peer.ros.spin_until(lambda: stamps <= {stamp_of(m) for _, m in peer.inputs}, 10.0)
    answered = [(t, m) for t, m in peer.inputs if stamp_of(m) in stamps]
    others = [(t, m) for t, m in peer.inputs if stamp_of(m) not in stamps]
    assert len(answered) == len(stamps), (len(answered), len(stamps))
    assert all(abs(m.effort[0]) > 0 for _, m in answered), 'running inputs must be nonzero'
    assert all(list(m.effort) == [0.0] for _, m in others)
    # By stamp (the controller stamps a stale u = 0 with its clock, the states' clock): the
    # zero inputs lie between the first burst's last state and the second burst's first one.
    last_ns, resume_ns = first[-1][1], second[0][1]
    zeros = [(t, m) for t, m in others if stamp_of(m) < resume_ns + 50_000_000]
    assert zeros and all(stamp_of(m) > last_ns for _, m in zeros), \
        'zero inputs only without states'
    assert not [m for _, m in others if resume_ns + 50_000_000 < stamp_of(m) < second[-1][1]], \
        'zero inputs while states come'
    latency = (stamp_of(zeros[0][1]) - last_ns) / NS
    diag_latency = next(t for t, v in peer.diagnostics
                        if t > pause_start and v['phase'] == 'stale') - pause_start
    # The stale check runs every stale_timeout / 4 on the wall clock.
    assert stale_timeout <= latency <= stale_timeout * 1.25 + 0.25, latency
    resumed = next(t for t, m in answered if stamp_of(m) == second[0][1]) - second[0][0]
    print(f'\nstale: first zero input {latency * 1e3:.0f} ms after the last state '
          f'(stale_timeout {stale_timeout * 1e3:.0f} ms), STALE in /diagnostics after '
          f'{diag_latency * 1e3:.0f} ms (1 Hz reports); {len(zeros)} zero inputs in a '
          f'{pause:.1f} s pause; first state after the pause answered in '
          f'{resumed * 1e3:.1f} ms')


# ------------------------------------------------------------------ 4. process faults (realtime)
def realtime_params(tmp_path: Path, **changes: Any) -> Path:
    return write_params(tmp_path / 'double_integrator.yaml',
                        **{**DOUBLE_INTEGRATOR, 'dt': 0.002, 'mode': 'realtime',
                           'stop_time': 0.0, **changes})


def phases(peer: Peer, since: float) -> list[str]:
    """Return the controller's phases reported since `since`, without repeats."""
    out: list[str] = []
    for t, v in peer.diagnostics:
        if t >= since and (not out or out[-1] != v['phase']):
            out.append(v['phase'])
    return out


def test_plant_killed_and_restarted_controller_goes_stale_and_resumes(node_env, ros, tmp_path):
    params = realtime_params(tmp_path)
    with NodeProcess('controller', ros_args(params), node_env) as controller:
        peer = Peer(ros, status=False)
        peer.wait_ready(controller, services=False)
        with NodeProcess('plant', ros_args(params), node_env) as plant:
            peer.wait_diagnostics(lambda v: v['phase'] == 'running', timeout=STARTUP_TIMEOUT)
            peer.spin(1.0)
            plant.proc.kill()
            assert plant.wait(10.0) == -signal.SIGKILL
            killed = time.monotonic()
            killed_ns = wall_stamp_ns()
        # A realtime plant starved for more than stale_timeout on a loaded host makes a stale
        # episode before the kill (seen once in CI: stale_events 2 after the kill): the kill's
        # episode is the one reported after it, counted on top of those before.
        before = int(peer.diagnostics[-1][1]['stale_events']) if peer.diagnostics else 0
        peer.wait_diagnostics(
            lambda v: v['phase'] == 'stale' and int(v['stale_events']) > before, timeout=5.0,
            since=killed)
        # By stamp, not by arrival (a slow host delivers answers to the last states late):
        # every state is stamped before the kill, so every input stamped after it is a stale
        # u = 0, and there are some.
        assert peer.ros.spin_until(lambda: any(stamp_of(m) > killed_ns for _, m in peer.inputs),
                                   5.0)
        gone = [m for _, m in peer.inputs if stamp_of(m) > killed_ns]
        assert all(list(m.effort) == [0.0] for m in gone), gone
        latency = next(t for t, m in peer.inputs if t > killed and list(m.effort) == [0.0]) \
            - killed
        restart = time.monotonic()
        with NodeProcess('plant', ros_args(params), node_env) as plant:
            _, values = peer.wait_diagnostics(lambda v: v['phase'] == 'running',
                                              timeout=STARTUP_TIMEOUT)

            def resumed():
                return [m for t, m in peer.inputs if t > restart and m.effort[0] != 0.0]
            # 100 answered states: 0.2 s of the 500 Hz loop on an idle host.
            assert peer.ros.spin_until(lambda: len(resumed()) > 100, 30.0), \
                f'the loop did not resume: {len(resumed())} nonzero inputs'
            back = resumed()
            assert plant.returncode is None, plant.output()
        assert controller.returncode is None, controller.output()
        no_traceback(controller)
        seen = phases(peer, 0.0)
        assert seen[-2:] == ['stale', 'running'] and 'running' in seen[:-2], seen
        print(f'\nplant SIGKILL + restart: stale episodes before the kill: {before}; controller '
              f'phases {" -> ".join(seen)}; first zero '
              f'input {latency * 1e3:.0f} ms after the kill; {len(back)} nonzero inputs '
              f'from the restarted loop')


def state_at(peer: Peer, stamp_ns: int):
    """Return the received state whose stamp is nearest `stamp_ns`."""
    return min(peer.states, key=lambda m: abs(stamp_of(m) - stamp_ns))


# Realtime: the second controller must be up before T_c on the wall clock. Its start (a
# process, the design, discovery) took up to 4.8 s beside two busy loops (measured
# 2026-12-24); with the automatic T = 10 s a slow phase of `make test` could pass T_c before
# it answered. T = 15 s leaves 13 s after the kill, and the test says so when it does
# not. No rerun: nine full runs since T = 15 s (fresh clones, `.ci/run`, two beside other work)
# passed it the first time.
RESTART_T = 15.0


def test_controller_killed_and_restarted_resumes_the_maneuver_and_converges(node_env, ros,
                                                                            tmp_path):
    params = realtime_params(tmp_path, T=RESTART_T)
    design = make_design(DOUBLE_INTEGRATOR, T=RESTART_T)
    assert design.T == RESTART_T
    peer = Peer(ros, status=False)
    peer.subscribe_states()
    first = NodeProcess('controller', ros_args(params), node_env)
    with first:
        peer.wait_ready(first, services=False)
        # A realtime plant integrates from its first tick on, before the controller is
        # matched; the maneuver starts at the first state the controller gets. The test
        # stops the plant once T has passed on the maneuver clock.
        plant = NodeProcess('plant', ros_args(params), node_env)
        with plant:
            ok = peer.ros.spin_until(lambda: peer.designs[-1]['maneuver_start'] > 0,
                                     STARTUP_TIMEOUT, until_exit=plant)
            assert ok, plant.output()
            start_s = peer.designs[-1]['maneuver_start']
            start_ns = round(start_s * NS)
            kill_at = 2.0
            assert peer.ros.spin_until(
                # The peer's own state subscription may match the plant after the controller.
                lambda: peer.states and stamp_of(peer.states[-1]) - start_ns >= kill_at * NS,
                10.0)
            first.proc.kill()
            assert first.wait(10.0) == -signal.SIGKILL
            killed = time.monotonic()
            x_kill = np.array(peer.states[-1].position)
            designs = len(peer.designs)
            with NodeProcess('controller', ros_args(params, f'maneuver_start:={start_s!r}'),
                             node_env) as second:
                assert peer.ros.spin_until(lambda: len(peer.designs) > designs,
                                           STARTUP_TIMEOUT, until_exit=second), second.output()
                assert peer.designs[-1]['maneuver_start'] == pytest.approx(start_s, abs=1e-6)
                assert peer.ros.spin_until(
                    lambda: any(t > killed and m.effort[0] != 0.0 for t, m in peer.inputs),
                    STARTUP_TIMEOUT, until_exit=second), second.output()
                resumed = next(t for t, m in peer.inputs if t > killed and m.effort[0] != 0.0)
                t_resumed = (stamp_of(peer.states[-1]) - start_ns) / NS
                assert t_resumed < design.T_c, (
                    f'the restarted controller answered at t = {t_resumed:.2f} s, after T_c ='
                    f' {design.T_c:g} s: the host took {resumed - killed:.1f} s to start it')
                x_resumed = np.array(peer.states[-1].position)
                end_ns = start_ns + round((design.T + 0.3) * NS)
                assert peer.ros.spin_until(lambda: stamp_of(peer.states[-1]) >= end_ns,
                                           design.T + 30.0, until_exit=plant), plant.output()
                assert plant.stop() == 0, plant.output()
                assert second.returncode is None, second.output()
                no_traceback(second)
    x0 = np.array(state_at(peer, start_ns).position)
    x_T = np.array(state_at(peer, start_ns + round(design.T * NS)).position)
    x_Tc = np.array(state_at(peer, start_ns + round(design.T_c * NS)).position)
    ratio = np.linalg.norm(x_T) / np.linalg.norm(x0)
    print(f'\ncontroller SIGKILL at t = {kill_at} s (x = {x_kill.round(4).tolist()}), '
          f'restarted with maneuver_start: loop resumed {resumed - killed:.2f} s later at '
          f't = {t_resumed:.2f} s (x = {x_resumed.round(4).tolist()}); '
          f'||x(T_c)|| = {np.linalg.norm(x_Tc):.2e}, ||x(T)|| = {np.linalg.norm(x_T):.2e} '
          f'= {ratio:.1e} ||x0|| (x0 = x(0) = {x0.round(4).tolist()}, T = {design.T:g} s)')
    # The restarted law drives the state on from where the realtime plant drifted to while no
    # controller answered (2.2 and 4.3 s on a slow host in one CI run, 0.1 s on an idle one):
    # ||x(T)|| is judged against x(t_r). An uncertified realtime loop with a gap of seconds
    # has no 1e-3 ||x(0)|| guarantee (observed 3.7e-6 .. 4.8e-2 ||x(0)||).
    from ptstab_ros.core.laws import StatusEvaluator
    V_resumed = StatusEvaluator(design)(t_resumed, x_resumed)[1]
    decay = np.linalg.norm(x_T) / np.linalg.norm(x_resumed)
    assert decay <= 0.2, (decay, x_resumed, V_resumed)
    print(f'||x(T)|| = {decay:.1e} ||x(t_r)||, V(t_r, x(t_r)) = {V_resumed:.3g} '
          f'(E(gamma(t_r)): V <= {design.method.level_limit:g})')


@pytest.mark.parametrize('sig, repeats', [(signal.SIGINT, 1), (signal.SIGTERM, 1),
                                          (signal.SIGINT, 20)],
                         ids=['SIGINT', 'SIGTERM', 'SIGINT-burst'])
def test_signal_to_every_node_ends_the_run_cleanly(node_env, ros, tmp_path, sig, repeats):
    """
    One signal, or a burst of 20 (Ctrl-C held down): a clean exit 0, no traceback.

    The burst is what broke rclpy's own handling: a KeyboardInterrupt raised inside the
    shutdown work, or inside rclpy's Task constructor (a traceback from Task.__del__).
    """
    from ptstab_ros.mcap_reader import read_run
    from rosbags.highlevel import AnyReader
    params = realtime_params(tmp_path)
    output = tmp_path / 'run.mcap'
    peer = Peer(ros, status=False)
    with NodeProcess('recorder', ros_args(params, f'output:={output}',
                                          'stop_on_plant_exit:=false'), node_env) as recorder, \
            NodeProcess('controller', ros_args(params), node_env) as controller, \
            NodeProcess('plant', ros_args(params), node_env) as plant:
        nodes = {'recorder': recorder, 'controller': controller, 'plant': plant}
        peer.wait_diagnostics(lambda v: v['phase'] == 'running', timeout=STARTUP_TIMEOUT)
        # The recorder matches the controller's design writer on its own schedule (once in CI,
        # on a slow host, not within the 2 s below): the signals come after it stored one.
        assert ros.spin_until(lambda: 'design record 1 stored' in recorder.stderr(),
                              STARTUP_TIMEOUT), recorder.output()
        peer.spin(2.0)
        for proc in nodes.values():
            assert proc.returncode is None, proc.output()
        for _ in range(repeats):
            for proc in nodes.values():
                proc.proc.send_signal(sig)     # a no-op once the process has been reaped
            time.sleep(0.002)
        codes = {}
        for name, proc in nodes.items():
            try:
                codes[name] = proc.wait(15.0)
            except subprocess.TimeoutExpired:
                codes[name] = 'hung'
        # Every node's outcome in one message, so a failure names all that misbehaved.
        bad = [f'{name}: exit {codes[name]}\n{proc.output()}' for name, proc in nodes.items()
               if codes[name] != 0 or 'Traceback' in proc.stdout() + proc.stderr()]
        assert not bad, '\n'.join(bad)
        assert 'wrote' in recorder.stderr(), recorder.output()
    with warnings.catch_warnings():
        warnings.simplefilter('error')             # a truncation warning fails the test
        with AnyReader([output]) as reader:
            counts: dict[str, int] = {}
            for connection, _, raw in reader.messages():
                reader.deserialize(raw, connection.msgtype)
                counts[connection.topic] = counts.get(connection.topic, 0) + 1
        log = read_run(output)
    assert not log.truncated
    # The recorder may match the plant's writer later than the controller's: no exact counts.
    assert counts['/state'] > 100 and counts['/input'] > 100, counts
    assert counts['/design'] >= 1 and log.design is not None, counts
    print(f'\n{signal.Signals(sig).name} x{repeats} to plant, controller, recorder: '
          f'exit codes {codes}; '
          f'MCAP complete ({output.stat().st_size} bytes, {counts["/state"]} states, '
          f'{counts["/input"]} inputs)')


# ------------------------------------------------------------------ 5. at and after T
def test_lockstep_run_to_three_T_stays_finite_frozen_and_decaying(node_env, ros, tmp_path):
    design = make_design(DOUBLE_INTEGRATOR)
    T = design.T
    # 4 ms (7,500 steps to 3 T): the claims below hold with the same bounds at this rate
    # (the offline sampled loop: ||x(T)|| = 3.6e-9 ||x(0)||, 7.6e-44 per T/2 window after T;
    # the frozen loop's |eigenvalue| 0.924, 0.955 at 2 ms, 1.43 at 5 ms: unstable there).
    dt = 0.004
    params = write_params(tmp_path / 'lockstep.yaml', **{
        **DOUBLE_INTEGRATOR, 'dt': dt, 'mode': 'lockstep', 'stop_time': 3 * T})
    # The recorder's depth: a keep-last 10 reader of a starved test process loses samples.
    from ptstab_ros.protocol import RECORDER_QOS as QOS
    from sensor_msgs.msg import JointState
    node = ros.node('after_T')
    # Raw messages: the test keeps up with the loop without deserializing in Python.
    raw: dict[str, list[bytes]] = {'state': [], 'input': [], 'status': []}
    for topic, store in raw.items():
        node.create_subscription(JointState, topic, store.append, QOS, raw=True)
    # Every state from t = 0: the plant starts once the controller reports this reader of
    # state (the lockstep plant waits for the readers the controller reports); a plant started
    # at once may not have discovered it yet and begin without it (once: a window after T
    # without any state).
    from ptstab_ros.protocol import DESIGN_QOS
    from std_msgs.msg import UInt32
    reported: list[int] = []
    node.create_subscription(UInt32, 'state_readers', lambda m: reported.append(m.data),
                             DESIGN_QOS)
    with NodeProcess('controller', ros_args(params), node_env) as controller:
        assert ros.spin_until(lambda: reported and reported[-1] >= 1, 60.0,
                              until_exit=controller), controller.output()
        with NodeProcess('plant', ros_args(params), node_env) as plant:
            assert ros.spin_until(lambda: plant.returncode is not None, 120.0), 'plant runs'
            assert plant.returncode == 0, plant.output()
            ros.spin_until(lambda: False, 0.5)
            assert controller.returncode is None, controller.output()
            no_traceback(controller)
            no_traceback(plant)
            summary = re.search(r'plant summary: .*', plant.stderr() + plant.stdout())
            assert summary, plant.output()
    steps = round(3 * T / dt)
    assert f'steps={steps} ' in summary.group(0), summary.group(0)
    assert 'nonfinite=0 ' in summary.group(0) and 'malformed=0 ' in summary.group(0)

    from rclpy.serialization import deserialize_message
    msgs = {k: [deserialize_message(b, JointState) for b in v] for k, v in raw.items()}
    t_state = np.array([stamp_of(m) / NS for m in msgs['state']])
    x = np.array([m.position for m in msgs['state']])
    u = np.array([m.effort for m in msgs['input']])
    status = np.array([m.position for m in msgs['status']])
    # Everything the test saw is finite, from t = 0 to 3 T.
    assert np.isfinite(x).all() and np.isfinite(u).all() and np.isfinite(status).all()
    assert t_state[0] == 0.0 and t_state[-1] == pytest.approx(3 * T), (t_state[0], t_state[-1])
    # All of them (a state the plant re-sent while its answer was on the way comes twice).
    assert len(np.unique(t_state)) == steps + 1, f'{len(np.unique(t_state))} of {steps + 1}'
    after = status[:, 0] >= T
    assert after.sum() > 0.5 * (2 * T / dt), 'too few status messages after T'
    frozen = status[:, 0] >= design.T_c
    assert np.all(status[frozen, 1] == design.gamma_c), 'gamma_bar != gamma_c after T_c'
    assert np.all(status[~frozen, 1] < design.gamma_c)
    # Lockstep is the offline sampled loop (test_closed_loop.py): ||x(T)|| = 3.6e-9 ||x(0)||
    # at dt = 4 ms. After T the frozen-gain loop contracts by about 7.6e-44 per T/2 = 5 s
    # (1e-50 at 2 ms); the state's norm over each T/2 window is at most 1e-40 of the
    # previous one's (or exactly 0 after underflow).
    norms = np.linalg.norm(x, axis=1)
    windows = [norms[(t_state >= a) & (t_state < a + T / 2)].max()
               for a in np.arange(T, 3 * T, T / 2)]
    assert all(b <= 1e-40 * a or b == 0.0 for a, b in zip(windows, windows[1:])), windows
    x_T = norms[np.argmin(abs(t_state - T))]
    assert x_T <= 1e-8 * np.linalg.norm(DOUBLE_INTEGRATOR['x0']), x_T
    print(f'\nlockstep to 3T = {3 * T:g} s: {steps} steps, all finite; gamma_bar = gamma_c = '
          f'{design.gamma_c:.4g} on {frozen.sum()} statuses after T_c; ||x|| at T, 1.5T, ..: '
          + ', '.join(f'{w:.1e}' for w in [x_T] + windows))


def test_maneuver_clock_past_T_answers_with_the_frozen_gain(node_env, ros, tmp_path):
    """
    Documented behaviour: a maneuver_start far in the past is accepted.

    every state is answered with u = sat(-(1/2 + eta) B^T P(gamma_c) x), the gain frozen at T_c,
    phase 'frozen', without a warning about the clock (the guarantee of the design no longer
    applies; the report warns of the states' 1-s interval, at which the frozen loop is not
    stable).
    """
    design = make_design(DOUBLE_INTEGRATOR)
    params = write_params(tmp_path / 'di.yaml', **DOUBLE_INTEGRATOR)
    eta = DOUBLE_INTEGRATOR['eta']
    with NodeProcess('controller', ros_args(params, 'maneuver_start:=1.0',
                                            'stale_timeout:=60.0'), node_env) as proc:
        peer = Peer(ros)
        peer.wait_ready(proc, services=False)
        assert peer.designs[-1]['maneuver_start'] == 1.0
        for k, x in enumerate([[1e-4, -2e-4], [3e-5, 1e-5], [0.5, -0.3], [-2.0, 1.0]]):
            stamp = (1000 + k) * NS
            u = peer.exchange(stamp, x)
            assert peer.ros.spin_until(lambda: any(stamp_of(s) == stamp for s in peer.statuses),
                                       5.0)
            s = next(s for s in peer.statuses if stamp_of(s) == stamp).position
            frozen = np.clip(-(0.5 + eta) * design.K_c @ np.array(x), -1.0, 1.0)
            np.testing.assert_allclose(u, frozen, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(u, expected_input(design, 999.0 + k, x),
                                       rtol=0, atol=1e-15)
            assert s[0] == pytest.approx(999.0 + k) and s[1] == design.gamma_c
            assert np.isfinite(s).all()
        _, values = peer.wait_diagnostics(lambda v: v['states'] == '4', timeout=5.0)
        assert values['phase'] == 'frozen' and values['maneuvers'] == '0', values
        assert proc.returncode is None
        no_traceback(proc)
