# SPDX-License-Identifier: Apache-2.0
"""
In-process tests of ptstab_ros.controller_core.ControllerCore: no DDS, no rclpy.

Reference inputs come from the law of the same design built offline (core.laws.make_law);
the Lyapunov function from its closed form V = 2 n gamma_bar x^T P(gamma_bar) x.
"""
from __future__ import annotations

import math

from conftest import PAPER_EXAMPLE
import numpy as np
import pytest

NS = 1_000_000_000


@pytest.fixture(scope='module')
def paper():
    from ptstab_ros.core.params import load_params_file
    from ptstab_ros.controller_core import build_design
    params = load_params_file(str(PAPER_EXAMPLE))
    return params, build_design(params)


@pytest.fixture(scope='module')
def paper_d2(paper):
    from ptstab_ros.controller_core import build_design
    return build_design({**paper[0], 'D': 2.0})


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def make_core(built, eta: float = 5.0, start_ns=None):
    from ptstab_ros.controller_core import ControllerCore, Maneuver
    logs, records = [], []
    clock = Clock()
    core = ControllerCore(log=lambda level, msg: logs.append((level, msg)),
                          on_record=records.append, clock=clock)
    announcement = core.configure(Maneuver.build(built[0], eta, built[1]), start_ns)
    return core, logs, records, clock, announcement


def law(design, t, x, eta=5.0):
    from ptstab_ros.core.laws import make_law
    return make_law(design, eta)(t, np.asarray(x, float))


X = np.array([0.3, -0.1, 0.2, -0.3])


def test_inactive_until_restart_answers_zero_then_the_law(paper):
    design = paper[1][0]
    core, logs, records, _, announcement = make_core(paper[1])
    assert core.phase == 'inactive' and announcement.effective_from_ns == -1
    u, status = core.answer(1 * NS, X)               # inactive: u = 0, record in force
    assert list(u) == [0.0] and status[3] == 0.0
    assert records[-1].effective_from_ns == 1 * NS and records[-1].zero_input
    assert core.phase == 'inactive' and core.counters['maneuvers'] == 1
    core.restart(None, activating=True)
    assert core.phase == 'waiting'
    u, status = core.answer(5 * NS, X)                # t = 0 at the restart's first state
    u_ref, U_ref = law(design, 0.0, X)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-12)
    assert records[-1].effective_from_ns == 5 * NS and records[-1].maneuver_start_ns == 5 * NS
    assert not records[-1].zero_input and core.phase == 'running'
    u, status = core.answer(6 * NS, X)
    u_ref, U_ref = law(design, 1.0, X)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-12)
    g = design.gamma_bar(1.0)
    assert status[0] == 1.0 and status[1] == pytest.approx(g, rel=1e-12)
    assert status[2] == pytest.approx(2 * 4 * g * X @ design.P_bar(1.0) @ X, rel=1e-10)
    np.testing.assert_allclose(status[4:], U_ref, rtol=1e-12)
    assert len(records) == 2, 'no change queued: no new record'
    assert core.counters['maneuvers'] == 2 and core.counters['states'] == 3


def test_frozen_after_T_c_and_stopped_gives_zero(paper):
    design = paper[1][0]
    core, _, records, _, _ = make_core(paper[1])
    core.restart(None)
    core.answer(0, X)
    core.answer(round(design.T_c * NS) + 1, X)
    assert core.phase == 'frozen'
    core.stop()
    assert core.phase == 'stopped'
    u, status = core.answer(70 * NS, X)
    assert list(u) == [0.0] and list(status[3:]) == [0.0, 0.0]
    assert records[-1].zero_input and records[-1].effective_from_ns == 70 * NS
    assert core.phase == 'stopped'
    assert core.active_or_refusal() == ''
    core.stop('inactive')
    assert 'not active (inactive)' in core.active_or_refusal()


def test_saturation_is_counted_and_flagged(paper):
    design = paper[1][0]
    core, *_ = make_core(paper[1])
    core.restart(None)
    big = np.full(4, 3.0)
    u, status = core.answer(1 * NS, big)
    _, U_ref = law(design, 0.0, big)
    assert np.any(np.abs(U_ref) > design.system.u_max)
    assert status[3] == 1.0 and abs(u[0]) <= design.system.u_max
    core.answer(2 * NS, X * 0.01)
    assert core.counters['saturated_steps'] == 1


def test_drops_reanswer_and_throttled_warnings(paper):
    core, logs, _, clock, _ = make_core(paper[1])
    core.restart(None)
    u1, _ = core.answer(1 * NS, X)
    u1 = u1.copy()
    assert core.answer(2 * NS, X[:3]) == (None, None)
    assert core.answer(3 * NS, np.array([0.1, math.nan, 0, 0])) == (None, None)
    assert core.answer(1 * NS, X + 1) == (None, None)         # same stamp, other state
    assert core.answer(NS // 2, X) == (None, None)            # backward
    u, status = core.answer(1 * NS, X.copy())                 # the same state again
    assert status is None and list(u) == list(u1)
    c = core.counters
    assert (c['dropped_length'], c['dropped_nonfinite'], c['dropped_stamp'],
            c['reanswered']) == (1, 1, 3, 1)
    assert c['states'] == 1 and c['inputs'] == 1
    warnings = [m for level, m in logs if level == 'warning']
    assert sum('not after the last' in m for m in warnings) == 1, 'throttled per kind'
    clock.now += 1.5
    core.answer(NS // 4, X)
    assert sum('not after the last' in m for level, m in logs) == 2


def test_eta_change_applies_at_the_next_state_with_its_record(paper):
    design = paper[1][0]
    core, _, records, _, _ = make_core(paper[1])
    core.restart(None)
    core.answer(10 * NS, X)
    core.set_eta(2.0)
    assert records[-1].eta == 5.0, 'queued, not yet in force'
    u, _ = core.answer(11 * NS, X)
    np.testing.assert_allclose(u, law(design, 1.0, X, eta=2.0)[0], rtol=0, atol=1e-12)
    assert records[-1].eta == 2.0 and records[-1].effective_from_ns == 11 * NS
    assert records[-1].maneuver_start_ns == 10 * NS


def test_design_change_pending_until_restart_then_attributed_by_stamp(paper, paper_d2):
    from ptstab_ros.controller_core import Maneuver
    old, new = paper[1][0], paper_d2[0]
    core, _, records, _, _ = make_core(paper[1])
    core.restart(None)
    core.answer(10 * NS, X)
    core.set_pending({'D': 2.0}, Maneuver.build(new, 5.0, paper_d2[1]))
    u, _ = core.answer(12 * NS, X)
    np.testing.assert_allclose(u, law(old, 2.0, X)[0], rtol=0, atol=1e-12)
    assert core.pending is not None
    message = core.restart(None)
    assert 'new design (D=2.0)' in message and core.pending is None
    # The states after ~/start: the first one is t = 0 of the new design, its record says so.
    u, _ = core.answer(20 * NS, X)
    np.testing.assert_allclose(u, law(new, 0.0, X)[0], rtol=0, atol=1e-12)
    assert records[-1].effective_from_ns == 20 * NS
    assert records[-1].results['gamma0'] == pytest.approx(new.gamma0, rel=1e-12)
    assert records[-2].results['gamma0'] == pytest.approx(old.gamma0, rel=1e-12)
    # eta while a design is pending goes to both
    core.set_pending({'D': 1.0}, Maneuver.build(old, 5.0, paper[1][1]))
    core.set_eta(1.0)
    assert core.pending.eta == 1.0


def test_resized_input_after_a_design_with_two_inputs(paper):
    from ptstab_ros.controller_core import build_design, Maneuver
    B2 = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]
    built = build_design({**paper[0], 'B': B2, 'u_max': 2.0})
    core, *_ = make_core(paper[1])
    core.restart(None)
    assert len(core.answer(1 * NS, X)[0]) == 1
    core.set_pending({'B': B2}, Maneuver.build(built[0], 5.0, built[1]))
    core.restart(None)
    u, status = core.answer(2 * NS, 4 * X)
    np.testing.assert_allclose(u, law(built[0], 0.0, 4 * X)[0], rtol=0, atol=1e-12)
    assert len(u) == 2 and len(status) == 6


def test_stale_once_per_episode_and_resume(paper):
    core, logs, _, clock, _ = make_core(paper[1])
    assert not core.check_stale(0.5), 'inactive: never stale'
    core.restart(None)
    core.answer(1 * NS, X)
    clock.now += 0.4
    assert not core.check_stale(0.5)
    clock.now += 0.2
    assert core.check_stale(0.5) and core.phase == 'stale' and list(core.u) == [0.0]
    assert core.check_stale(0.5)
    assert core.counters['stale_events'] == 1
    core.answer(2 * NS, X)
    assert core.phase == 'running' and ('info', 'states resumed') in logs
    clock.now += 1.0
    assert core.check_stale(0.5) and core.counters['stale_events'] == 2


def test_maneuver_start_resumes_a_maneuver(paper):
    design = paper[1][0]
    core, _, records, _, announcement = make_core(paper[1], start_ns=30 * NS)
    assert announcement.maneuver_start_ns == 30 * NS
    core.restart(30 * NS, activating=True)
    u, status = core.answer(40 * NS, X)
    assert status[0] == 10.0
    np.testing.assert_allclose(u, law(design, 10.0, X)[0], rtol=0, atol=1e-12)
    assert records[-1].maneuver_start_ns == 30 * NS


def test_slow_samples_against_the_certified_sample_time(paper):
    from ptstab_ros.controller_core import build_design
    built = build_design({**paper[0], 'sample_time': 0.02})
    core, *_ = make_core(built)
    core.restart(None)
    for k in range(3):
        core.answer(k * 20_000_000, X)
    assert core.counters['slow_samples'] == 0
    core.answer(2 * 20_000_000 + 50_000_000, X)
    assert core.counters['slow_samples'] == 1 and core.max_interval_ns == 50_000_000


def test_continuous_design_at_a_rate_it_is_unstable_at_warns(paper):
    # Reference: the frozen loop x+ = (Ad - (1/2 + eta) Bd K_c) x with the zero-order hold
    # from scipy's expm of [[A, B], [0, 0]] dt (docs/classes.md: the paper example at eta = 5
    # is stable up to dt = 1.05 ms).
    from ptstab_ros.diagnostics import controller_report, OK, WARN
    from scipy.linalg import expm
    design = paper[1][0]
    n, m = design.n, design.m

    def radius(dt):
        E = np.zeros((n + m, n + m))
        E[:n, :n], E[:n, n:] = design.system.A, design.system.B * design.system.u_max
        F = expm(E * dt)
        return max(abs(np.linalg.eigvals(F[:n, :n] - 5.5 * F[:n, n:] @ design.K_c)))
    for dt_ns, expected in ((1_000_000, OK), (2_000_000, WARN)):
        core, logs, *_ = make_core(paper[1])
        core.restart(None)
        assert core.frozen_loop_at_rate() is None            # no interval yet
        for k in range(40):
            core.answer(k * dt_ns, X)
        level, message, values = controller_report(core, dict(core.counters))
        v = dict(values)
        assert v['state_interval'] == dt_ns / NS
        assert v['frozen_loop_spectral_radius'] == pytest.approx(radius(dt_ns / NS), rel=1e-9)
        assert level == expected and (radius(dt_ns / NS) < 1.0) == (expected == OK)
        warned = [msg for lvl, msg in logs if 'not stable at the state interval' in msg]
        if expected == WARN:
            assert 'set sample_time: 0.002 ' in message and len(warned) == 1, message
            # The same bin again (1 % jitter): no second computation, no second warning.
            core.answer(39 * dt_ns + int(1.01 * dt_ns), X)
            controller_report(core, dict(core.counters))
            assert len([msg for _, msg in logs if 'not stable at the state' in msg]) == 1
        else:
            assert message == 'running' and not warned
    # A design certified at its sample time: its own check (slow_samples), not this one.
    from ptstab_ros.controller_core import build_design
    core, *_ = make_core(build_design({**paper[0], 'sample_time': 0.02}))
    core.restart(None)
    for k in range(3):
        core.answer(k * 20_000_000, X)
    assert core.frozen_loop_at_rate() is None
    assert 'frozen_loop_spectral_radius' not in dict(controller_report(core, {})[2])


def test_diagnostics_report_levels(paper):
    from ptstab_ros.diagnostics import controller_report, ERROR, OK, WARN
    core, *_ = make_core(paper[1])
    core.restart(None)
    core.answer(1 * NS, X)
    level, message, values = controller_report(core, {})
    assert level == OK and message == 'running' and dict(values)['states'] == 1
    reported = dict(core.counters)
    core.answer(0, X)
    level, _, _ = controller_report(core, reported)
    assert level == WARN
    level, message, values = controller_report(
        core, dict(core.counters), build={'request': 'D=2.0', 'in_progress': True})
    assert level == OK and 'building a design (D=2.0)' in message
    level, message, _ = controller_report(
        core, dict(core.counters), publishers={'extra': ['/rogue'], 'topic': 'state'})
    assert level == ERROR and '/rogue' in message


def test_build_design_pickles_and_refuses_with_the_reason(paper):
    import pickle
    from ptstab_ros.controller_core import build_design
    from ptstab_ros.core.system import DesignError
    design, certificate = pickle.loads(pickle.dumps(paper[1]))
    assert design.gamma0 == pytest.approx(paper[1][0].gamma0, rel=0)
    with pytest.raises(DesignError, match='certified bound'):
        build_design({**paper[0], 'T': 10.0})


def test_design_builder_runs_in_another_process_and_reports_refusals(paper):
    import os
    from ptstab_ros.controller_core import DesignBuilder
    from ptstab_ros.core.system import DesignError
    builder = DesignBuilder()
    try:
        future = builder.submit({**paper[0], 'D': 2.0})
        design, _ = future.result(timeout=120)
        assert design.spec.omega.level is not None
        pid = builder._future and next(iter(builder._pool._processes))
        assert pid != os.getpid()
        with pytest.raises(DesignError, match='certified bound'):
            builder.submit({**paper[0], 'T': 10.0}).result(timeout=120)
    finally:
        builder.close()


OWNER = r"""
import sys, time
from ptstab_ros.controller_core import DesignBuilder
b = DesignBuilder()
b.start()
pool = b._pool
while not pool._processes:
    time.sleep(0.05)
worker = next(iter(pool._processes))
import multiprocessing.forkserver as fs
print(worker, fs._forkserver._forkserver_pid, flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    """Return whether pid exists and is not a zombie (/proc)."""
    try:
        with open(f'/proc/{pid}/stat', 'rb') as f:
            return f.read().rsplit(b')', 1)[1].split()[0] != b'Z'
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_design_worker_and_forkserver_end_when_the_node_is_killed():
    # A node killed outright (SIGKILL: it closes nothing) left its design worker and the
    # forkserver waiting forever (two orphans of about 85 MB each per killed controller).
    import signal
    import subprocess
    import sys
    import time
    proc = subprocess.Popen([sys.executable, '-c', OWNER], stdout=subprocess.PIPE, text=True)
    try:
        worker, server = map(int, proc.stdout.readline().split())
        assert _alive(worker) and _alive(server)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while (_alive(worker) or _alive(server)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _alive(worker) and not _alive(server), (worker, server)
    finally:
        proc.kill()
        proc.wait()
