# SPDX-License-Identifier: Apache-2.0
"""
Closed loop over DDS: plant and controller processes on the paper example, lockstep, 5 ms.

The session's shared run (fixture ``paper_run``: plant, controller and recorder, the paper
example certified for 5 ms, to T + 1 s) is held against the offline sampled-loop simulation of
the same design (ptstab_ros.core.simulate): every state, input and status, as the recorder's
readers (depth 10000, reliable) received them. The loop's rate against a bare rclpy ping-pong
is a benchmark: bench/bench_pingpong.py --controller config/paper_example.yaml.
"""
from __future__ import annotations

from dataclasses import dataclass

import loop_runs
import numpy as np
import pytest

# Multi-process, and the first test to run records the shared run of 13,000 steps.
pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]

NS = loop_runs.NS
DT = loop_runs.SHARED_DT


@dataclass
class Loop:
    """The recorded DDS loop on the stamps 0, dt, ..., stop_time, and its offline twin."""

    design: object
    x0: np.ndarray
    sim: object
    steps: int
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: np.ndarray


def first_by_stamp(series) -> dict[int, np.ndarray]:
    """Stamp (ns) -> values of the first message with that stamp (a re-answer repeats it)."""
    out: dict[int, np.ndarray] = {}
    for t, values in zip(series.t, series.values):
        out.setdefault(round(t * NS), values)
    return out


@pytest.fixture(scope='module')
def loop(paper_run) -> Loop:
    from ptstab_ros.core.simulate import simulate
    from ptstab_ros.mcap_reader import read_run
    design, _, x0 = loop_runs.certified_design(DT, paper_run.params_file)
    stop_time = design.T + 1.0   # the demo's stop_time
    sim = simulate(design, x0, dt=DT, t_end=stop_time)
    log = read_run(paper_run.mcap)
    states, inputs, statuses = (first_by_stamp(s) for s in (log.state, log.input, log.status))
    steps = round(stop_time / DT)
    stamps = np.arange(steps + 1) * round(DT * NS)
    missing = {k: [s for s in stamps[:steps] if s not in d][:5]
               for k, d in (('state', states), ('input', inputs), ('status', statuses))}
    assert not any(missing.values()), f'samples not received (first few): {missing}'
    assert stamps[-1] in states
    return Loop(design, x0, sim, steps, stamps / NS,
                np.array([states[s] for s in stamps]),
                np.array([inputs[s] for s in stamps[:steps]]),
                np.array([statuses[s] for s in stamps[:steps]]))


def test_every_sample_is_finite_and_the_status_clock_is_the_maneuver_time(loop):
    assert np.all(np.isfinite(loop.x)) and np.all(np.isfinite(loop.u))
    assert np.all(np.isfinite(loop.status))
    np.testing.assert_allclose(loop.status[:, 0], loop.t[:loop.steps], rtol=0, atol=1e-12)


def test_the_dds_loop_is_the_offline_sampled_loop_sample_by_sample(loop):
    # Every input within the bound; the loop is the offline sampled loop, sample by sample.
    assert np.max(np.abs(loop.u)) <= loop.design.system.u_max
    steps = loop.steps
    np.testing.assert_allclose(loop.x, loop.sim.x[:steps + 1], rtol=0,
                               atol=1e-9 * np.linalg.norm(loop.x0))
    np.testing.assert_allclose(loop.u, loop.sim.u[:steps], rtol=0, atol=1e-9)


def test_prescribed_time_then_frozen_gain_and_decay(loop):
    design, x = loop.design, loop.x
    # Prescribed time: ||x(T)|| <= 1e-6 ||x(0)||.
    kT = round(design.T / DT)
    assert np.linalg.norm(x[kT]) <= 1e-6 * np.linalg.norm(loop.x0)
    # After T_c the gain is frozen at gamma_c and ||x|| keeps decaying.
    kc = int(np.ceil(design.T_c / DT - 1e-9))
    np.testing.assert_allclose(loop.status[kc:, 1], design.gamma_c, rtol=1e-12)
    assert np.all(loop.status[:kc, 1] < design.gamma_c)
    norms = np.linalg.norm(x, axis=1)
    assert norms[-1] < 1e-3 * norms[kT]
    assert np.all(norms[kT:] <= norms[kT] * (1 + 1e-9))


def test_the_papers_metrics_of_the_dds_run_equal_the_offline_ones(loop):
    from ptstab_ros.core.simulate import metrics
    design, steps = loop.design, loop.steps
    kT = round(design.T / DT)
    ros_metrics = metrics(loop.t[:steps], loop.x[:steps], loop.u, loop.status[:, 4:], design.T,
                          design.system.u_max, True, loop.x[kT])
    for key in ('E_u', 'u_max'):
        assert ros_metrics[key] == pytest.approx(loop.sim.metrics[key], rel=0.01), key
    print(f'closed loop: {steps} steps; E_u = {ros_metrics["E_u"]:.6g}, u_max = '
          f'{ros_metrics["u_max"]:.6g}, ||x(T)||/||x0|| = '
          f'{np.linalg.norm(loop.x[kT]) / np.linalg.norm(loop.x0):.3g}')
