# SPDX-License-Identifier: Apache-2.0
"""`ptstab` command line: JSON keys, figures, exit code 2 with one clear line on bad input."""
import json
import math
import os
import signal
import subprocess
import sys

from conftest import PAPER_EXAMPLE, REPO
from ptstab_ros.progress import PHASES, THRESHOLD_ENV
import pytest

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration


def ptstab(*args, timeout=300, progress_after=None):
    # Progress lines only where a test asks for them: a loaded host makes any design slow
    # enough to print them, and the one-line error tests count stderr's lines.
    env = dict(os.environ)
    env[THRESHOLD_ENV] = str(1e9 if progress_after is None else progress_after)
    return subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, env=env)


def ptstab_in_process(capsys, monkeypatch, *args) -> subprocess.CompletedProcess:
    """Run ``ptstab *args`` in this process (``cli.main``): its exit code, stdout and stderr."""
    from ptstab_ros import cli
    monkeypatch.setenv(THRESHOLD_ENV, '1e9')
    capsys.readouterr()
    try:
        code = cli.main(list(args))
    except SystemExit as exc:   # argparse's usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(['ptstab', *args], code, out, err)


def test_design_json_keys_exactly():
    r = ptstab('design', '--params-file', str(PAPER_EXAMPLE), '--json')
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert list(out) == ['n', 'm', 'gamma0', 'T_f', 'T_theorem2', 'T', 'T_c', 'gamma_c', 'delta_c',
                         'sample_time', 'epsilon', 'epsilon_certified', 'eta', 'eta_max',
                         'x_Tc_bound', 'lambda_max_P0', 'lambda_min_Pc', 'decay_factor',
                         'omega_level', 'rounding']
    # continuous-time certificate of the proof (Theorem 2, Remark 2) for T_c = T - 0.2 s
    assert out['sample_time'] == 0.0 and out['epsilon'] is None
    # the chain of docs/certificate.md from the printed ingredients
    chain = math.sqrt(out['gamma0'] * out['lambda_max_P0'] * out['decay_factor']
                      / (out['gamma_c'] * out['lambda_min_Pc']))
    assert chain == pytest.approx(out['x_Tc_bound'], rel=1e-12)
    assert chain * math.exp(-out['gamma_c'] * (out['T'] - out['T_c']) / 2) == pytest.approx(
        out['epsilon_certified'], rel=1e-12)
    assert out['omega_level'] <= 4.0 and 0 < out['rounding'] < 1e-9
    assert 5e-5 < out['epsilon_certified'] < 2e-4 and out['eta_max'] is None
    # gamma0: 0 in the file = the largest admissible, 0.085693 (the paper prints 0.0856)
    assert int(out['gamma0'] * 1e4) == 856 and out['T'] == 64.0 and out['T_f'] < 63.74


def test_design_overrides():
    r = ptstab(
        'design', '--params-file', str(PAPER_EXAMPLE), '--json', '--D', '2', '--gamma0', '0.0466'
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)['T'] == 108.0
    r = ptstab('design', '--json', '--param', 'schedule=reciprocal')
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)['T'] == 101.0   # Theorem 2: (2n + delta_c)/(2n gamma0) = 100.6


def test_simulate_json_and_plot(tmp_path):
    png = tmp_path / 'run.png'
    r = ptstab('simulate', '--params-file', str(PAPER_EXAMPLE), '--json', '--plot', str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert list(out) == ['u_max', 'E_u', 'x_norm_T', 'x_norm_T_rel', 'x0', 'x0_source',
                         'sample_time', 'epsilon', 'epsilon_certified', 'eta', 'eta_max',
                         'x_Tc_bound', 'lambda_max_P0', 'lambda_min_Pc', 'decay_factor',
                         'omega_level', 'rounding', 'T', 'T_c', 'gamma_c']
    assert out['x0'] == [0.5, -0.5, 0.5, -0.5] and out['x0_source'] == 'given'
    assert out['u_max'] <= 1.0 and out['x_norm_T'] <= 1e-8
    assert png.stat().st_size > 10_000
    r = ptstab('simulate', '--json', '--law', 'song2017', '--x0', '1.5,-1.5,1.5,-1.5',
               '--D', '3', '--gamma0', '0.032')
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == {'u_max', 'E_u', 'x_norm_T', 'x_norm_T_rel', 'x0', 'x0_source', 'U_max',
                        'E_U', 'sample_time', 'epsilon', 'epsilon_certified', 'eta', 'T', 'T_c',
                        'gamma_c'} and out['U_max'] > 1.0
    assert out['epsilon_certified'] is None   # no certificate for song2017


def test_design_sample_time_and_epsilon():
    r = ptstab('design', '--sample-time', '0.02', '--epsilon', '1e-5', '--json')
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out['sample_time'] == 0.02 and out['epsilon'] == 1e-5
    assert out['epsilon_certified'] <= 1e-5 and 0 <= out['eta'] <= out['eta_max']
    # sampled chain: the product of the per-sample factors up to T is decay_factor
    assert math.sqrt(out['gamma0'] * out['lambda_max_P0'] * out['decay_factor']
                     / (out['gamma_c'] * out['lambda_min_Pc'])) == pytest.approx(
        out['epsilon_certified'], rel=1e-12)
    assert 0 < out['rho_c'] < 1
    assert out['T'] == int(out['T']) and out['T_c'] < out['T']


def test_simulate_dt_alone_designs_for_the_rate():
    r = ptstab('simulate', '--dt', '0.02', '--json')
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out['sample_time'] == 0.02
    assert out['x_norm_T_rel'] <= out['epsilon_certified'] < 1e-2


def test_impossible_request_exit_2_names_what_would_work():
    r = ptstab('design', '--sample-time', '0.02', '--epsilon', '1e-6', '--eta', '5', '--T', '64')
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'epsilon = 1e-06 needs T >= ' in lines[0], r.stderr


@pytest.mark.parametrize(
    'args,message',
    [
        (['design', '--param', 'T=10'], 'T = 10 is below the certified bound'),
        (['design', '--D', '-1'], 'D must be > 0, got -1.0'),
        (
            ['design', '--param', 'A=[0,0,0,0]', '--param', 'n=2', '--param', 'B=[1,1]'],
            'not controllable',
        ),
        (['design', '--param', 'law=pid'], "unknown law 'pid'"),
        (['design', '--params-file', '/nonexistent/file.yaml'], 'cannot read parameter file'),
        (['simulate', '--x0', '1,2'], 'x0 must have n = 4 entries, got 2'),
        (['design', '--eta', '-2'], 'eta must be >= 0'),
        (['design', '--epsilon', '2'], 'epsilon must be < 1, got 2.0'),
        (['design', '--param', 'margin=-1'], '--param margin=-1: margin must be >= 0, got -1.0'),
        (['simulate', '--param', 'x0=[1, .nan]'], 'x0 has a non-finite entry nan (index 1)'),
        (['design', '--param', 'gamma=1'], "--param gamma=1: no parameter 'gamma'"),
        (['design', '--sample-time', '-1'], 'sample_time must be >= 0'),
    ],
)
def test_bad_input_exit_2_one_line(args, message, capsys, monkeypatch):
    # In process (cli.main); test_bad_input_as_the_command_line runs two as the command.
    r = ptstab_in_process(capsys, monkeypatch, *args)
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert 'Traceback' not in r.stderr


@pytest.mark.parametrize('args,message', [
    (['design', '--D', '-1'], 'D must be > 0, got -1.0'),                # the design refuses
    (['simulate', '--x0', '1,2'], 'x0 must have n = 4 entries, got 2'),  # the input refused
])
def test_bad_input_as_the_command_line(args, message):
    r = ptstab(*args)
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert lines[0].startswith(f'ptstab {args[0]}: error: ') and 'Traceback' not in r.stderr


REPRODUCE_KEYS = ['D', 'gamma0', 'T_f', 'T', 'T_c', 'gamma_c', 'delta_c', 'u_max', 'E_u',
                  'U2_max', 'E_U2']
REPRODUCE_FILES = ('tables.md', 'fig1_delta.png', 'fig2_xie_zhou.png', 'fig3_song.png')


def check_reproduce_files(out_dir, out):
    """Every file is written; Table 1 puts the paper's T_f beside this run's (the JSON's)."""
    from ptstab_ros.cli import PAPER
    for name in REPRODUCE_FILES:
        assert (out_dir / name).stat().st_size > 500, name
    saved = json.loads((out_dir / 'reproduce.json').read_text())
    assert {key: saved[key] for key in out} == out
    text = (out_dir / 'tables.md').read_text()
    for D, T_f in zip(out['D'], out['T_f']):
        assert f"{PAPER['T_f'][PAPER['D'].index(D)]:.2f} \\| {T_f:.4f}" in text, text


def test_reproduce_one_column_json_and_files(tmp_path):
    """`ptstab reproduce --D 1`: the paper's D = 1 column (Table 1, Table 2's text)."""
    r = ptstab('reproduce', '--out', str(tmp_path), '--json', '--D', '1')
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert list(out) == REPRODUCE_KEYS and out['D'] == [1]
    # the paper's Table 1: T = 64, T_f = 63.74
    assert out['T'] == [64.0] and abs(out['T_f'][0] - 63.74) <= 0.01
    assert out['u_max'][0] <= 1.0
    # the paper's text on Table 2: U2_max < u_max for D = 1
    assert out['U2_max'][0] < out['u_max'][0]
    check_reproduce_files(tmp_path, out)


@pytest.mark.xslow   # all four columns: 5-10 s here; the table is bench/bench_design.py's
def test_reproduce_json_and_files(tmp_path):
    r = ptstab('reproduce', '--out', str(tmp_path), '--json', timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert list(out) == REPRODUCE_KEYS
    assert out['T'] == [64.0, 108.0, 150.0, 192.0]
    assert all(abs(a - b) <= 0.01 for a, b in zip(out['T_f'], [63.74, 107.38, 149.97, 191.85]))
    assert all(u <= 1.0 for u in out['u_max'])
    # the paper's text on Table 2: U2_max < u_max for D = 1, above 1 for D = 3 and 4, and
    # E_U2 > E_u for D = 3 and 4
    assert out['U2_max'][0] < out['u_max'][0]
    assert out['U2_max'][2] > 1.0 and out['U2_max'][3] > 1.0
    assert out['E_U2'][2] > out['E_u'][2] and out['E_U2'][3] > out['E_u'][3]
    check_reproduce_files(tmp_path, out)


def test_readme_certificate_block_runs():
    """
    Check README's `ptstab design --sample-time` block.

    Every command runs, the first as quoted.
    """
    import re
    readme = (REPO / 'README.md').read_text()
    blocks = [b for b in re.findall(r'^```[a-z]*\n(.*?)^```', readme, re.S | re.M)
              if 'ptstab design --sample-time' in b]
    assert len(blocks) == 1
    commands = [line.split('#', 1) for line in blocks[0].strip().splitlines()]
    outputs = []
    for command, *_ in commands:
        words = command.split()
        assert words[0] == 'ptstab'
        r = ptstab(*words[1:])
        assert r.returncode == 0, r.stderr
        outputs.append(json.loads(r.stdout))
    first = outputs[0]
    # README's comment says what the first command prints: T_c and the certified epsilon.
    quoted = re.search(r'T_c .*?: ([0-9.]+) s, certified ([0-9.e-]+)', commands[0][1])
    assert quoted, commands[0]
    assert first['T_c'] == float(quoted[1])
    assert f"{first['epsilon_certified']:.2g}" == f'{float(quoted[2]):.2g}'
    # Without --epsilon, T_c is the truncation with the smallest certified epsilon at the
    # rate (README, ptstab_ros.core.certificate.certified_design): T_c -+ 0.1 s certify no less.
    for T_c in (first['T_c'] - 0.1, first['T_c'] + 0.1):
        r = ptstab(*commands[0][0].split()[1:], '--param', f'T_c={T_c:.6g}')
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)['epsilon_certified'] >= first['epsilon_certified']
    assert outputs[1]['epsilon_certified'] <= 1e-5
    assert outputs[2]['x_norm_T_rel'] <= outputs[2]['epsilon_certified']


def test_design_progress_on_stderr_and_quiet():
    """PTSTAB_PROGRESS_AFTER=0: every phase of the design, with its fraction, on stderr."""
    env = dict(os.environ, PTSTAB_PROGRESS_AFTER='0')
    r = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'design', '--json'], cwd=REPO,
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    json.loads(r.stdout)   # stdout stays one JSON object
    lines = r.stderr.splitlines()
    for k, phase in enumerate(PHASES, 1):
        assert any(line.startswith(f'ptstab design: design phase {k}/{len(PHASES)}: {phase}')
                   for line in lines), r.stderr
    assert 'Traceback' not in r.stderr
    for command in ('design', 'simulate'):
        r = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', command, '--json',
                            '--quiet'], cwd=REPO, capture_output=True, text=True, timeout=300,
                           env=env)
        assert r.returncode == 0 and r.stderr == '', r.stderr


def test_ctrl_c_interrupts_a_design(tmp_path):
    """
    SIGINT to `ptstab design` of the 64-state bench plant: one line, exit 130, no traceback.

    Its design takes seconds (bench/bench_design.py): SIGINT follows its first phase line.
    """
    sys.path.insert(0, str(REPO / 'bench'))
    from systems import chain_blocks
    A, B = chain_blocks(64)
    params = tmp_path / 'plant64.yaml'
    params.write_text('/**:\n  ros__parameters:\n'
                      f'    A: {A.ravel().tolist()}\n    B: {B.ravel().tolist()}\n'
                      '    n: 64\n    u_max: 1.0\n    omega: ball\n    D: 1.0\n')
    env = dict(os.environ, PTSTAB_PROGRESS_AFTER='0')
    # SIGINT at its default in the child even when this test runs with it ignored (a
    # background job): Python then turns it into KeyboardInterrupt.
    proc = subprocess.Popen([sys.executable, '-m', 'ptstab_ros.cli', 'design', '--params-file',
                             str(params)], cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        first = proc.stderr.readline()   # the design has started: its first phase
        assert 'design phase 1/' in first, first
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, (out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1].startswith('ptstab design: interrupted by Ctrl-C'), err
    assert 'Traceback' not in err and out == ''
