# SPDX-License-Identifier: Apache-2.0
"""
The paper example through the ROS loop with the design certified for each sample time.

Plant, controller, recorder in lockstep: every `ptstab check` claim holds, observed <= certified.
"""
from __future__ import annotations

import json

from conftest import PAPER_EXAMPLE
import pytest
import yaml

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

SAMPLE_TIMES = (0.001, 0.002, 0.005, 0.01, 0.02)


def certified_params_file(tmp_path, dt: float):
    """Return the paper example's file with dt = sample_time = dt (T_c chosen for the rate)."""
    data = yaml.safe_load(PAPER_EXAMPLE.read_text())
    data['/**']['ros__parameters'].update(dt=dt, sample_time=dt)
    path = tmp_path / f'paper_dt{dt:g}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('dt', SAMPLE_TIMES)
def test_certified_lockstep_loop(tmp_path, dt):
    from ptstab_ros.demo import run_demo
    run_dir, all_hold = run_demo(tmp_path, f'dt{dt:g}', str(certified_params_file(tmp_path, dt)))
    summary = json.loads((run_dir / 'summary.json').read_text())
    checks = summary['checks']
    cert = checks['certificate']
    assert all_hold, checks
    assert cert['sample_time'] == dt and cert['recorded']['sample_time'] == dt
    conv = checks['convergence']
    assert conv['tolerance'] == cert['epsilon_certified']
    assert conv['x_T_rel'] <= cert['epsilon_certified']
    assert checks['envelope']['holds'] and checks['envelope']['samples'] >= 64 / dt
    assert checks['initial_set']['holds'] and checks['sample_rate']['uniform']
    assert checks['input_bound']['holds'] and checks['recompute']['holds']
    d = checks['design']
    print(f"dt = {dt:g}: eta = {d['eta']:g}, T_c = {d['T_c']:g}, gamma_c = {d['gamma_c']:.4g},"
          f" certified {cert['epsilon_certified']:.3g}, observed {conv['x_T_rel']:.3g},"
          f" wall {summary['wall_time_s']:.1f} s")
