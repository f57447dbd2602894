# SPDX-License-Identifier: Apache-2.0
"""Tests of plant_sim: the exact ZOH integrator (closed forms) and the plant node over DDS."""
from __future__ import annotations

import math
import re

from conftest import PAPER_EXAMPLE
from loop_runs import plant_summary
import numpy as np
from plant_sim.integrator import as_matrix, infer_dimensions, zoh_matrices, ZOHPlant
import pytest
from rosproc import NodeProcess, run_node
from scipy.linalg import expm

A_PAPER = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -2, -2]], dtype=float)
B_PAPER = np.array([[0.0], [0.0], [0.0], [1.0]])
X0_PAPER = 0.5 * np.array([1.0, -1.0, 1.0, -1.0])


# ------------------------------------------------------------------ integrator
def test_double_integrator_constant_input_closed_form():
    dt = 0.01
    plant = ZOHPlant([0, 1, 0, 0], [0, 1], dt)
    x, v, u = 0.7, -1.3, 0.4
    expected = [x + v * dt + u * dt ** 2 / 2, v + u * dt]
    np.testing.assert_allclose(plant.step([x, v], u), expected, rtol=1e-14, atol=0)


def test_scalar_stable_system_closed_form():
    a, b, dt, x, u = -2.0, 3.0, 0.05, 1.5, -0.2
    plant = ZOHPlant([[a]], [[b]], dt)
    expected = math.exp(a * dt) * x + math.expm1(a * dt) / a * b * u
    np.testing.assert_allclose(plant.step([x], [u]), [expected], rtol=1e-14)


def test_zoh_matches_exact_solution_over_many_steps():
    """100 steps of the paper's plant (singular A) equal the exact solution at t = 1."""
    dt, u = 0.01, 0.3
    plant = ZOHPlant(A_PAPER, B_PAPER, dt)
    x = X0_PAPER
    for _ in range(100):
        x = plant.step(x, u)
    np.testing.assert_allclose(x, exact_trajectory(X0_PAPER, u, [1.0])[0], rtol=0, atol=1e-13)


def test_zoh_matrices_satisfy_defining_identity():
    """d/dt Ad = A Ad, and Bd = A^-1 (Ad - I) B for an invertible A."""
    A = np.array([[-1.0, 2.0], [0.0, -3.0]])
    B = np.array([[1.0], [0.5]])
    Ad, Bd = zoh_matrices(A, B, 0.1)
    np.testing.assert_allclose(Ad, expm(0.1 * A), rtol=1e-14)
    np.testing.assert_allclose(Bd, np.linalg.solve(A, (Ad - np.eye(2)) @ B), rtol=1e-13)


@pytest.mark.parametrize('a_len, b_len, n, match', [
    (3, 1, 0, r'A: expected n\*n values'),
    (4, 3, 0, r'B: expected n\*m values \(2xm'),
    (4, 2, 3, r'A: expected 9 values \(3x3'),
    (4, 2, -1, r'n: must be >= 0'),
])
def test_dimension_errors_name_the_parameter(a_len, b_len, n, match):
    with pytest.raises(ValueError, match=match):
        infer_dimensions(a_len, b_len, n)


def test_validation_errors():
    with pytest.raises(ValueError, match=r'A: expected shape \(2, 2\), got \(2, 3\)'):
        as_matrix('A', np.zeros((2, 3)), 2, 2)
    with pytest.raises(ValueError, match='B: all entries must be finite'):
        ZOHPlant([0, 1, 0, 0], [0, math.nan], 0.1)
    with pytest.raises(ValueError, match='dt: must be a finite number > 0'):
        ZOHPlant([0, 1, 0, 0], [0, 1], 0.0)


def exact_trajectory(x0: np.ndarray, u: float, times) -> np.ndarray:
    """x(t) for constant u from one matrix exponential per t (no stepping)."""
    n = len(x0)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A_PAPER
    M[:n, n] = B_PAPER[:, 0] * u
    z0 = np.append(x0, 1.0)
    return np.array([(expm(M * t) @ z0)[:n] for t in times])


# ------------------------------------------------------------------ node over DDS
class LockstepPeer:
    """
    Test-side controller: answers every state with ``answers(stamp)``.

    ``answers`` returns a list of (stamp, effort) pairs, published in that order.
    """

    def __init__(self, ros, answers, namespace=''):
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        self.JointState = JointState
        self.answers = answers
        self.states: dict[int, list[float]] = {}
        self.clock_ns: list[int] = []
        self.names: list[str] = []
        self.node = ros.node('lockstep_peer', namespace=namespace)
        self.pub = self.node.create_publisher(JointState, 'input', 10)
        self.node.create_subscription(JointState, 'state', self.on_state, 10)
        self.node.create_subscription(Clock, '/clock', self.on_clock, 10)

    @staticmethod
    def ns(stamp) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def on_clock(self, msg) -> None:
        self.clock_ns.append(self.ns(msg.clock))

    def on_state(self, msg) -> None:
        self.names = list(msg.name)
        self.states.setdefault(self.ns(msg.header.stamp), list(msg.position))
        for stamp, effort in self.answers(msg.header.stamp):
            answer = self.JointState()
            answer.header.stamp = stamp
            answer.name = ['u1']
            answer.effort = [float(effort)]
            self.pub.publish(answer)


def constant(u):
    """Answer each state once with effort u."""
    return lambda stamp: [(stamp, u)]


def plant_args(*overrides: str) -> list[str]:
    args = ['--ros-args', '--params-file', str(PAPER_EXAMPLE),
            '-p', 'dt:=0.01', '-p', 'stop_time:=1.0']
    for o in overrides:
        args += ['-p', o]
    return args


def run_lockstep(ros, node_env, answers, *overrides, final_ns=1_000_000_000):
    """Run the plant against a LockstepPeer until it exits; (peer, plant log)."""
    peer = LockstepPeer(ros, answers)
    with NodeProcess('plant', plant_args(*overrides), node_env) as plant:
        ros.spin_until(lambda: plant.returncode is not None, timeout=60)
        # The last state was delivered (answered or acknowledged) before the plant exited;
        # take it off the queue.
        ros.spin_until(lambda: final_ns in peer.states, timeout=5)
        assert plant.returncode == 0, plant.output()
        return peer, plant.stderr() + plant.stdout()


def summary_count(log: str, name: str) -> int:
    return int(plant_summary(log)[name])


def test_lockstep_matches_exact_trajectory_and_rejects_nonfinite(ros, node_env):
    """100 steps at u = 0.3; at t_10 a NaN input with the right stamp comes first."""
    def answers(stamp):
        if stamp.sec == 0 and stamp.nanosec == 100_000_000:
            return [(stamp, math.nan), (stamp, 0.3)]
        return [(stamp, 0.3)]

    peer, log = run_lockstep(ros, node_env, answers)
    stamps = sorted(peer.states)
    assert stamps == [k * 10_000_000 for k in range(101)]
    assert peer.names == ['x1', 'x2', 'x3', 'x4']
    got = np.array([peer.states[s] for s in stamps])
    expected = exact_trajectory(X0_PAPER, 0.3, [k * 0.01 for k in range(101)])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert peer.clock_ns == sorted(peer.clock_ns) and peer.clock_ns[-1] == 1_000_000_000
    assert len(set(peer.clock_ns)) >= 90
    assert summary_count(log, 'steps') == 100
    assert summary_count(log, 'nonfinite') == 1
    assert summary_count(log, 'clipped') == 0


def test_lockstep_waits_for_min_subscribers_of_state(ros, node_env):
    from sensor_msgs.msg import JointState
    peer = LockstepPeer(ros, constant(0.0))
    with NodeProcess('plant', plant_args('min_subscribers:=2'), node_env) as plant:
        assert ros.spin_until(lambda: peer.node.count_subscribers('/input') == 1, 60), \
            plant.output()
        ros.spin_until(lambda: bool(peer.states), timeout=2.0)
        assert not peer.states, 'the plant started with one subscriber of state'
        recorder = ros.node('second_subscriber')
        recorder.create_subscription(JointState, 'state', lambda _m: None, 10)
        ros.spin_until(lambda: plant.returncode is not None, timeout=60)
        assert plant.returncode == 0, plant.output()
    assert min(peer.states) == 0 and len(peer.states) >= 100


def test_lockstep_clips_input_to_u_max(ros, node_env):
    peer, log = run_lockstep(ros, node_env, constant(5.0), 'u_max:=1.0')
    stamps = sorted(peer.states)
    got = np.array([peer.states[s] for s in stamps])
    expected = exact_trajectory(X0_PAPER, 1.0, [k * 0.01 for k in range(101)])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert summary_count(log, 'clipped') == 100


def test_lockstep_drops_inputs_with_other_stamps(ros, node_env):
    """Check that an input stamped for another sample is dropped and counted; the loop goes on."""
    from builtin_interfaces.msg import Time
    LockstepPeer(ros, lambda stamp: [(Time(sec=7), 9.0), (stamp, 0.3)])
    with NodeProcess('plant', plant_args('stop_time:=0.2'), node_env) as plant:
        ros.spin_until(lambda: plant.returncode is not None, timeout=60)
        assert plant.returncode == 0, plant.output()
        log = plant.stderr() + plant.stdout()
    assert summary_count(log, 'steps') == 20
    assert summary_count(log, 'dropped') >= 20
    assert summary_count(log, 'clipped') == 0


@pytest.mark.parametrize('override, message', [
    ('u_max:=-1.0', r'u_max must be > 0, got -1\.0'),
    ('x0:=[1.0, 2.0]', 'x0: expected 4 values'),
    ('mode:=fast', "unknown mode 'fast'; expected one of: lockstep, realtime"),
    ('stop_time:=.inf', 'stop_time must be finite, got inf'),
    ('A:=[0, 1, 0, 0]', "'A'.*expecting type 'DOUBLE_ARRAY'"),
    ('B:=[1.0, 0.0, 0.0]', r'B: expected n\*m values'),
])
def test_bad_parameters_exit_2_with_one_line(node_env, override, message):
    result = run_node('plant', plant_args(override), node_env)
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(message, lines[0]), result.stderr
    assert 'Traceback' not in result.stderr


def test_realtime_runs_to_stop_time_and_counts_ticks_without_input(node_env):
    # No controller: every tick integrates u = 0 before any input arrived ('waiting'), none
    # after an input went stale (test_robustness covers stale inputs with a controller).
    result = run_node('plant', plant_args('mode:=realtime', 'stop_time:=0.2'), node_env)
    assert result.returncode == 0, result
    assert summary_count(result.stderr + result.stdout, 'steps') == 20
    assert summary_count(result.stderr + result.stdout, 'waiting') == 20
    assert summary_count(result.stderr + result.stdout, 'stale') == 0


def test_realtime_time_follows_the_wall_clock_through_a_stall(node_env):
    """
    A plant process stopped for 0.5 s integrates the periods it missed when it resumes.

    The simulated time stays on the wall clock's grid (t_0 + k * dt), as a physical plant's
    would, instead of falling behind by the stall (the code before counted one step per tick
    and ended 0.5 s late). 0.5 s at dt = 0.01 is 50 periods; the tick that ends the stall
    integrates them (``late`` = periods without a tick of their own, at least 49 - 1 for the
    timer's rounding).
    """
    import signal
    import time
    with NodeProcess('plant', plant_args('mode:=realtime', 'stop_time:=2.0'),
                     node_env) as plant:
        deadline = time.monotonic() + 60.0
        while 'realtime plant' not in plant.output() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        plant.proc.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        plant.proc.send_signal(signal.SIGCONT)
        assert plant.wait(60.0) == 0, plant.output()
        log = plant.output()
    assert summary_count(log, 'steps') == 200, log
    assert summary_count(log, 'waiting') == 200, log
    assert summary_count(log, 'late') >= 48, log


def test_topics_are_relative_and_clock_absolute(ros, node_env):
    """In namespace /sim the loop runs on /sim/state and /sim/input; /clock stays global."""
    peer = LockstepPeer(ros, constant(0.0), namespace='/sim')
    args = plant_args('stop_time:=0.05') + ['-r', '__ns:=/sim']
    with NodeProcess('plant', args, node_env) as plant:
        ros.spin_until(lambda: plant.returncode is not None, timeout=60)
        ros.spin_until(lambda: 50_000_000 in peer.states, timeout=5)
        assert plant.returncode == 0, plant.output()
    assert sorted(peer.states) == [k * 10_000_000 for k in range(6)]
    assert peer.clock_ns[-1] == 50_000_000


def test_runtime_parameters_are_validated_and_reset_applies_x0(ros, node_env):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from std_srvs.srv import Trigger

    peer = LockstepPeer(ros, lambda stamp: [])
    node = peer.node
    set_params = node.create_client(SetParameters, '/plant/set_parameters')
    reset = node.create_client(Trigger, '/plant/reset')

    def call(client, request):
        assert ros.spin_until(client.service_is_ready, timeout=20)
        future = client.call_async(request)
        assert ros.spin_until(future.done, timeout=10)
        return future.result()

    def double_array(name, values):
        return ParameterMsg(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values))

    with NodeProcess('plant', plant_args('stop_time:=0.0'), node_env) as plant:
        assert ros.spin_until(lambda: 0 in peer.states, timeout=20), plant.output()
        refused = call(set_params, SetParameters.Request(parameters=[
            double_array('x0', [1.0, 2.0]),
            double_array('B', [0.0, 0.0, 1.0]),
            ParameterMsg(name='u_max', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=0.0)),
            ParameterMsg(name='dt', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=0.1)),
        ]))
        reasons = [r.reason for r in refused.results]
        assert [r.successful for r in refused.results] == [False] * 4, reasons
        assert 'x0: expected 4 values' in reasons[0]
        assert 'B: expected 4 values' in reasons[1]
        assert 'u_max must be > 0, got 0.0' in reasons[2]
        assert 'read-only' in reasons[3]

        accepted = call(set_params, SetParameters.Request(
            parameters=[double_array('x0', [1.0, 2.0, 3.0, 4.0])]))
        assert accepted.results[0].successful, accepted.results[0].reason
        peer.states.clear()
        assert call(reset, Trigger.Request()).success
        assert ros.spin_until(lambda: 0 in peer.states, timeout=10)
        assert peer.states[0] == [1.0, 2.0, 3.0, 4.0]
        assert plant.stop() == 0, plant.output()


def test_unanswered_state_is_resent_so_a_late_controller_resumes(ros, node_env):
    """
    Check that the first x_0 goes unanswered (controller not ready).

    the re-sent one restarts the loop.
    """
    seen = []

    def answers(stamp):
        seen.append(stamp.nanosec)
        return [] if len(seen) == 1 else [(stamp, 0.3)]

    peer, log = run_lockstep(ros, node_env, answers, 'stop_time:=0.1', final_ns=100_000_000)
    assert seen[:2] == [0, 0]
    assert sorted(peer.states) == [k * 10_000_000 for k in range(11)]
    assert summary_count(log, 'resends') >= 1
