# SPDX-License-Identifier: Apache-2.0
"""Tests of `ptstab replay`: the recorded states through a live controller process."""

from pathlib import Path
import subprocess
import sys

from ptstab_ros.replay import IDENTICAL_TOL, replay, replay_run
import pytest

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / 'data'
FIXTURES = {
    'paper_dt0.05': 1301,
    'paper_eta0_dt0.01': 6501,
    'two_di_dt0.02': 701,
    'two_di_dt0.002': 7001,
}


@pytest.mark.parametrize('name', FIXTURES)
def test_replay_reproduces_recorded_inputs(name, domain_id):
    result = replay(DATA / f'{name}.mcap', {}, timeout=120.0, domain_id=domain_id)
    print(f"{name}: {result['states']} states replayed in {result['replay_s']:.2f} s "
          f"({result['steps_per_s']:.0f} steps/s), start-up {result['startup_s']:.1f} s, "
          f"max difference {result['max_difference']:.3g}")
    assert result['states'] == result['compared'] == FIXTURES[name]
    assert result['max_difference'] <= IDENTICAL_TOL
    assert result['controller_exit'] == 0


def test_replay_with_eta_override_reports_differences(domain_id):
    result = replay(DATA / 'two_di_dt0.02.mcap', {'eta': 2.0}, timeout=120.0,
                    domain_id=domain_id)
    assert result['compared'] == FIXTURES['two_di_dt0.02']
    assert result['max_difference'] > 0.01 and result['nonzero'] > 100
    assert 0.0 <= result['at_t'] <= 14.0


def test_replay_run_exit_codes(capsys):
    assert replay_run(DATA / 'two_di_dt0.02.mcap', [], timeout=120.0) == 0
    assert 'claim: identical within 1e-12: holds' in capsys.readouterr().out
    assert replay_run(DATA / 'two_di_dt0.02.mcap', ['eta=2'], timeout=120.0) == 0
    out = capsys.readouterr().out
    assert 'differences reported' in out and 'max |u_replay - u_recorded| = 0 ' not in out


def test_cli_replay_param_and_invalid_override():
    proc = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'replay',
                           str(DATA / 'paper_dt0.05.mcap'), '--param', 'eta=2.0'],
                          capture_output=True, text=True, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert 'compared 1301 inputs' in proc.stdout and 'differences reported' in proc.stdout
    assert 'ptstab replay:' in proc.stderr
    bad = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'replay',
                          str(DATA / 'two_di_dt0.02.mcap'), '--param', 'T=1.0'],
                         capture_output=True, text=True, cwd=REPO, timeout=300)
    assert bad.returncode == 2, bad.stderr
    assert 'controller exited with code 2' in bad.stderr and 'certified bound' in bad.stderr
