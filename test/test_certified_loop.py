# SPDX-License-Identifier: Apache-2.0
"""
The paper example's loop with the design certified for each sample time: every claim holds.

`ptstab check` (``ptstab_ros.check.analyze_run``) on a recording of the loop: every claim
holds, observed ||x(T)||/||x(0)|| <= certified epsilon. At 1 ms (the paper example's rate,
the demo's), 2, 10 and 20 ms the loop runs in-process: the certified design (what the
controller designs at configure), the offline zero-order-hold loop
(``ptstab_ros.core.simulate``) and an MCAP written by the package's writer as the recorder
writes a run (test/loop_runs.py). The DDS loop is that loop sample by sample
(test_closed_loop.py, at 1e-9); at 5 ms (200 Hz) plant, controller and recorder run over DDS
(the session's shared run, fixture ``paper_run``); the xslow tier (`make test-xslow`) runs the
other rates over DDS too. The table of every rate with wall times:
bench/bench_certified_loop.py.
"""
from __future__ import annotations

import loop_runs
import pytest

# Each rate's design certification and check take seconds.
OFFLINE_SAMPLE_TIMES = (loop_runs.PAPER_DT, 0.002, 0.01, 0.02)


def assert_certified_claims(checks: dict, dt: float) -> None:
    """Every claim of `ptstab check` holds with the certificate of sample time `dt`."""
    cert = checks['certificate']
    assert checks['all_hold'], checks
    assert cert['sample_time'] == dt and cert['recorded']['sample_time'] == dt
    conv = checks['convergence']
    assert conv['tolerance'] == cert['epsilon_certified']
    assert conv['x_T_rel'] <= cert['epsilon_certified']
    assert checks['envelope']['holds'] and checks['envelope']['samples'] >= 64 / dt
    assert checks['initial_set']['holds'] and checks['sample_rate']['uniform']
    assert checks['input_bound']['holds'] and checks['recompute']['holds']
    d = checks['design']
    print(f"dt = {dt:g}: eta = {d['eta']:g}, T_c = {d['T_c']:g}, gamma_c = {d['gamma_c']:.4g},"
          f" certified {cert['epsilon_certified']:.3g}, observed {conv['x_T_rel']:.3g}")


@pytest.mark.slow
@pytest.mark.parametrize('dt', OFFLINE_SAMPLE_TIMES)
def test_certified_loop_offline(tmp_path, dt):
    from ptstab_ros.check import analyze_run
    run = loop_runs.offline_run(tmp_path, dt)
    check, loaded, _, _ = analyze_run(run.mcap)
    # The file holds the loop: every sample of the simulation, each input recomputed.
    assert check.report['samples']['states'] == len(run.sim.t)
    assert check.report['recompute']['recomputed'] == len(run.sim.t)
    assert_certified_claims(check.report, dt)


@pytest.mark.integration
@pytest.mark.timeout(900)   # the shared run of the paper example over DDS (13,000 steps)
def test_certified_loop_over_dds(paper_run):
    assert paper_run.all_hold, paper_run.summary['checks']
    assert_certified_claims(paper_run.summary['checks'], loop_runs.SHARED_DT)


@pytest.mark.integration
@pytest.mark.xslow   # a run over DDS per rate: `make test-xslow`
@pytest.mark.timeout(900)
@pytest.mark.parametrize('dt', OFFLINE_SAMPLE_TIMES)
def test_certified_loop_over_dds_at_every_rate(tmp_path, dt):
    run = loop_runs.record_paper_run(tmp_path, dt)
    assert run.all_hold, run.summary['checks']
    assert_certified_claims(run.summary['checks'], dt)
