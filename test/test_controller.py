# SPDX-License-Identifier: Apache-2.0
"""Tests of the controller node as an OS process over DDS, driven by a test-side rclpy node."""
from __future__ import annotations

import math
import re

from conftest import PAPER_EXAMPLE
import numpy as np
from peers import controller_args, expected, make_design, NS, Peer, stamp_of, STARTUP_TIMEOUT
import pytest
from rosproc import NodeProcess, run_node

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration


# ------------------------------------------------------------------ start-up errors
@pytest.mark.parametrize('params, match', [
    (['n:=2', 'A:=[0.0, 0.0, 0.0, 0.0]', 'B:=[1.0, 1.0]'], r'not controllable'),
    (['T:=10.0'], r'T = 10 is below the certified bound.*= 63\.67'),
    (['eta:=-1.0'], r'eta'),
    (['law:=bogus'], r"unknown law 'bogus'"),
], ids=['uncontrollable', 'T_below_bound', 'negative_eta', 'unknown_law'])
def test_invalid_design_exits_2_with_one_line(node_env, params, match):
    result = run_node('controller', controller_args(*params), node_env, timeout=STARTUP_TIMEOUT)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith('controller: invalid ')
    assert 'Traceback' not in result.stderr + result.stdout
    assert re.search(match, lines[0]), lines[0]


def lyapunov(design, t: float, x) -> float:
    x = np.asarray(x, float)
    g = design.gamma_bar(t)
    return 2 * design.n * g * float(x @ design.P_bar(t) @ x)


@pytest.fixture
def controller(node_env, ros):
    """
    Yield a controller process on the paper example and a connected peer.

    The test sends states far apart in wall time; a long stale_timeout keeps the controller
    from going stale between them (the stale test shortens it).
    """
    with NodeProcess('controller', controller_args('stale_timeout:=100.0'), node_env) as proc:
        peer = Peer(ros)
        peer.wait_ready(proc)
        yield proc, peer
        assert proc.returncode is None, proc.output()


# ------------------------------------------------------------------ the per-state loop
def test_inputs_equal_the_law_and_are_stamped(controller, paper_design):
    proc, peer = controller
    d = paper_design
    assert peer.designs[-1]['gamma0'] == pytest.approx(d.gamma0, rel=1e-12)
    assert peer.designs[-1]['eta'] == 5.0
    rng = np.random.default_rng(1)
    start = 3 * NS + 250_000_000
    # t spans the start, the schedule (several Chebyshev pieces), T_c and beyond T.
    times = [0.0, 0.001, 1.5, 17.25, 40.0, 60.1, 63.5, 63.79, 63.8, 63.9, 64.0, 70.0]
    states = [rng.uniform(-1, 1, 4) * 0.5 for _ in times]
    states[3] = np.array([3.0, 3.0, 3.0, 3.0])          # far outside: saturates
    saturated = 0
    for t, x in zip(times, states):
        stamp = start + round(t * NS)
        u, status = peer.exchange_with_status(stamp, x)
        u_ref, U_ref = expected(d, t, x)
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-12)
        assert np.all(np.abs(u) <= d.system.u_max)
        assert list(status.name) == ['t', 'gamma_bar', 'V', 'saturated', 'U1']
        s = np.array(status.position)
        assert s[0] == pytest.approx(t, abs=1e-12)
        assert s[1] == pytest.approx(d.gamma_bar(t), rel=1e-12)
        assert s[2] == pytest.approx(lyapunov(d, t, x), rel=1e-10)
        assert s[3] == float(np.any(np.abs(U_ref) > d.system.u_max))
        np.testing.assert_allclose(s[4:], U_ref, rtol=1e-12)
        saturated += s[3] == 1.0
    assert saturated >= 1
    assert all(len(peer.answers(start + round(t * NS))) == 1 for t in times)
    values = peer.diagnostic_values(lambda v: v['states'] == str(len(times)))
    # States 6 s apart (the last two): a rate the continuous design's frozen loop is far from
    # stable at, which the report says (test_controller_core.py checks the radius).
    assert values['phase'] == 'frozen' and values['_message'].startswith(
        'frozen: the continuous-time design is not stable at the state interval 6000 ms'), values
    assert float(values['state_interval']) == pytest.approx(times[-1] - times[-2], abs=1e-9)
    assert values['saturated_steps'] == str(saturated)
    assert float(values['gamma_c']) == pytest.approx(d.gamma_c, rel=1e-12)
    assert values['maneuvers'] == '1'


def test_bad_states_are_dropped_counted_and_never_answered(controller, paper_design):
    proc, peer = controller
    x = np.array([0.1, -0.2, 0.3, -0.4])
    peer.exchange(1 * NS, x)
    bad = [(2 * NS, [0.1, 0.2, 0.3]),                       # wrong length
           (3 * NS, [0.1, math.nan, 0.3, 0.4]),            # NaN
           (4 * NS, [0.1, 0.2, math.inf, 0.4]),            # inf
           (1 * NS, [0.5, 0.5, 0.5, 0.5]),                 # repeated stamp, other state
           (NS // 2, x)]                                   # backward stamp
    for stamp, state in bad:
        peer.send(stamp, state)
    u = peer.exchange(5 * NS, x)                         # still running, answers again
    np.testing.assert_allclose(u, expected(paper_design, 4.0, x)[0], rtol=0, atol=1e-12)
    peer.settle()
    for stamp in (2 * NS, 3 * NS, 4 * NS, NS // 2):
        assert not peer.answers(stamp)
    assert len(peer.answers(1 * NS)) == 1
    assert all(np.all(np.isfinite(m.effort)) for _, m in peer.inputs)
    values = peer.diagnostic_values(lambda v: v['states'] == '2')
    assert (values['dropped_length'], values['dropped_nonfinite'], values['dropped_stamp']) \
        == ('1', '2', '2')
    assert values['inputs'] == '2'
    warned = [v for _, v in peer.diagnostics if v['dropped_stamp'] == '2']
    assert warned[0]['_level'] == 1, 'drops since the last report give WARN'

    # A lockstep plant re-sends a state it got no answer to: the same answer comes again.
    peer.send(5 * NS, x)
    assert peer.ros.spin_until(lambda: len(peer.answers(5 * NS)) == 2, 5.0)
    assert list(peer.answers(5 * NS)[1].effort) == list(peer.answers(5 * NS)[0].effort)


def test_stale_states_give_zero_input_then_recover(controller, paper_design):
    proc, peer = controller
    assert peer.set_parameter('stale_timeout', 0.2).successful
    assert not peer.set_parameter('stale_timeout', 0.0).successful
    x = np.array([0.2, -0.2, 0.2, -0.2])
    u = peer.exchange(1 * NS, x)
    assert abs(u[0]) > 0
    values = peer.diagnostic_values(lambda v: v['phase'] == 'stale', timeout=5.0)
    assert values['stale_events'] == '1' and values['_level'] == 1
    zeros = [m for _, m in peer.inputs if stamp_of(m) != 1 * NS]
    assert zeros and all(list(m.effort) == [0.0] for m in zeros)
    u = peer.exchange(2 * NS, x)
    np.testing.assert_allclose(u, expected(paper_design, 1.0, x)[0], rtol=0, atol=1e-12)
    # Recovered, then stale again after 0.2 s: one event per episode, not per zero input.
    values = peer.diagnostic_values(lambda v: v['stale_events'] == '2', timeout=5.0)
    peer.settle(1.5)
    assert peer.diagnostics[-1][1]['stale_events'] == '2'
    assert len([m for _, m in peer.inputs if stamp_of(m) not in (1 * NS, 2 * NS)]) > 5


# ------------------------------------------------------------------ parameters and services
def test_parameters_and_services(controller, paper_params, paper_design):
    proc, peer = controller
    x = np.array([0.3, -0.1, 0.2, -0.3])
    peer.exchange(10 * NS, x)

    # eta: live, seen in the very next input, and in the design record.
    result = peer.set_parameter('eta', 2.0)
    assert result.successful, result.reason
    u, status = peer.exchange_with_status(11 * NS, x)
    u_ref, U_ref = expected(paper_design, 1.0, x, eta=2.0)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(status.position[4:], U_ref, rtol=1e-12)
    assert peer.ros.spin_until(lambda: peer.designs[-1]['eta'] == 2.0, 5.0)
    refused = peer.set_parameter('eta', -0.5)
    assert not refused.successful and 'eta' in refused.reason

    # T below the certified bound: refused with the bound named, old value kept.
    refused = peer.set_parameter('T', 10.0)
    assert not refused.successful
    assert 'certified bound' in refused.reason and '63.67' in refused.reason, refused.reason

    # D = 2: accepted, pending until ~/start.
    result = peer.set_parameter('D', 2.0)
    assert result.successful, result.reason
    u = peer.exchange(12 * NS, x)
    np.testing.assert_allclose(u, expected(paper_design, 2.0, x, eta=2.0)[0], rtol=0,
                               atol=1e-12)
    assert peer.designs[-1]['gamma0'] == pytest.approx(paper_design.gamma0, rel=1e-12)

    response = peer.trigger('start')
    assert response.success and 'D=2.0' in response.message, response.message
    new = make_design(paper_params, D=2.0, eta=2.0)
    assert new.gamma0 == pytest.approx(0.0466, rel=1e-3)
    u = peer.exchange(20 * NS, x)                       # the new maneuver's t = 0
    np.testing.assert_allclose(u, expected(new, 0.0, x, eta=2.0)[0], rtol=0, atol=1e-12)
    u = peer.exchange(21 * NS, x)
    np.testing.assert_allclose(u, expected(new, 1.0, x, eta=2.0)[0], rtol=0, atol=1e-12)
    assert peer.ros.spin_until(lambda: peer.designs[-1]['maneuver_start'] == 20.0, 5.0)
    record = peer.designs[-1]
    assert record['gamma0'] == pytest.approx(new.gamma0, rel=1e-12)
    assert record['T'] == new.T and record['eta'] == 2.0

    # ~/stop: states are still answered, with zero input.
    response = peer.trigger('stop')
    assert response.success
    for k in range(3):
        u = peer.exchange((22 + k) * NS, x)
        assert list(u) == [0.0]
    values = peer.diagnostic_values(lambda v: v['phase'] == 'stopped')
    assert values['maneuvers'] == '2' and values['eta'] == '2.0'


def test_design_change_to_two_inputs_resizes_input_and_status(controller, paper_params):
    """
    B of another width (m = 1 -> 2) and a new u_max, applied at ~/start.

    Reference: the input computed offline by the law of the same design (make_design).
    """
    proc, peer = controller
    x = np.array([0.3, -0.1, 0.2, -0.3])
    u, status = peer.exchange_with_status(10 * NS, x)
    assert len(u) == 1 and len(status.position) == 5
    B2 = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]           # u1 drives x3, u2 drives x4
    for name, value in [('B', B2), ('u_max', 2.0)]:
        result = peer.set_parameter(name, value)
        assert result.successful, result.reason
    response = peer.trigger('start')
    assert response.success, response.message
    new = make_design(paper_params, B=B2, u_max=2.0)
    assert new.m == 2
    for t in [0.0, 1.0, 5.0]:                              # the new maneuver starts at 20 s
        u, status = peer.exchange_with_status(20 * NS + round(t * NS), 4 * x)
        u_ref, U_ref = expected(new, t, 4 * x)
        assert len(u) == 2, u
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-12)
        assert list(peer.answers(stamp_of(status))[-1].name) == ['u1', 'u2']
        assert list(status.name) == ['t', 'gamma_bar', 'V', 'saturated', 'U1', 'U2']
        np.testing.assert_allclose(status.position[4:], U_ref, rtol=1e-12)
        assert status.position[3] == float(np.any(np.abs(U_ref) > 2.0))
    assert proc.returncode is None, proc.output()


# ------------------------------------------------------------------ the sampled-data certificate
def test_certified_sample_time_warns_on_slow_states_and_bounds_eta(node_env, ros):
    """
    Check sample_time: the design certified for the rate, WARN on slow states, eta bounded.

    The design is certified for the rate (T_c chosen for it), the certificate is in the design
    record, WARN when a state interval exceeds it, eta beyond eta_max refused.
    """
    from ptstab_ros.core.params import certified_from_params, load_params_file
    dt = 0.02
    d, cert = certified_from_params({**load_params_file(str(PAPER_EXAMPLE)), 'sample_time': dt})
    args = controller_args('stale_timeout:=100.0', f'sample_time:={dt}')
    with NodeProcess('controller', args, node_env) as proc:
        peer = Peer(ros)
        peer.wait_ready(proc)
        record = peer.designs[-1]
        assert record['certificate']['sample_time'] == dt
        assert record['certificate']['epsilon_certified'] == pytest.approx(
            cert.epsilon_certified, rel=1e-9)
        assert record['T_c'] == d.T_c and record['T_c'] < 63.8
        x = np.array([0.5, -0.5, 0.5, -0.5])
        stamps = [0, round(dt * NS), round(2 * dt * NS)]
        for stamp in stamps:
            u = peer.exchange(stamp, x)
            np.testing.assert_allclose(u, expected(d, stamp / NS, x)[0], rtol=0, atol=1e-12)
        values = peer.diagnostic_values(lambda v: v['states'] == '3')
        assert values['_level'] == 0 and values['slow_samples'] == '0'
        assert float(values['sample_time']) == dt
        peer.exchange(stamps[-1] + round(2.5 * dt * NS), x)     # 2.5 dt after the last state
        values = peer.diagnostic_values(lambda v: v['states'] == '4')
        assert values['_level'] == 1 and values['slow_samples'] == '1'
        assert 'above the certified sample time' in values['_message']
        assert float(values['max_state_interval']) == pytest.approx(2.5 * dt)
        refused = peer.set_parameter('eta', cert.eta_max + 1.0)
        assert not refused.successful
        assert f'eta <= {cert.eta_max:g} is' in refused.reason
        assert peer.set_parameter('eta', 0.5 * cert.eta_max).successful
        assert proc.returncode is None, proc.output()


# ------------------------------------------------------------------ the executor switch
@pytest.mark.parametrize('executor', ['dispatcher', 'rclpy'])
def test_both_executors_answer_with_the_law_and_apply_a_design_change(node_env, ros,
                                                                      paper_params, executor):
    """
    PTSTAB_EXECUTOR picks ptstab_ros.spinning's Dispatcher or rclpy's SingleThreadedExecutor.

    Reference: the law of the same designs built offline (make_design).
    """
    env = {**node_env, 'PTSTAB_EXECUTOR': executor}
    with NodeProcess('controller', controller_args('stale_timeout:=100.0'), env) as proc:
        peer = Peer(ros)
        peer.wait_ready(proc)
        x = np.array([0.3, -0.1, 0.2, -0.3])
        old = make_design(paper_params)
        for k in range(3):
            u = peer.exchange((10 + k) * NS, x)
            np.testing.assert_allclose(u, expected(old, float(k), x)[0], rtol=0, atol=1e-12)
        result = peer.set_parameter('D', 2.0)
        assert result.successful, result.reason
        refused = peer.set_parameter('T', 10.0)
        assert not refused.successful and 'certified bound' in refused.reason
        assert peer.trigger('start').success
        u = peer.exchange(20 * NS, x)
        new = make_design(paper_params, D=2.0)
        np.testing.assert_allclose(u, expected(new, 0.0, x)[0], rtol=0, atol=1e-12)
        assert proc.returncode is None, proc.output()
        assert proc.stop() == 0, proc.output()
        assert 'Traceback' not in proc.output()
