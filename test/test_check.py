# SPDX-License-Identifier: Apache-2.0
"""Tests of `ptstab check` on the recorded fixtures (test/data, see make_fixtures.py)."""

import json
from pathlib import Path
import subprocess
import sys

import numpy as np
from ptstab_ros.check import analyze_run, check_run, CONVERGENCE_TOL, RECOMPUTE_TOL
from ptstab_ros.core.design import Design
from ptstab_ros.core.laws import make_law
from ptstab_ros.mcap_reader import read_run
from ptstab_ros.mcap_writer import McapRunWriter
from ptstab_ros.run_loader import stamps_ns
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

REPO = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / 'data'
# name: (dt, stop_time, n, m, ||x(T)||/||x0|| converges below CONVERGENCE_TOL)
# The sampled loop at the coarse sample times does not converge at T: once the gain is
# large (gamma_bar -> gamma_c) the zero-order-hold loop at dt = 0.05 / 0.02 s chatters
# between the bounds. The paper's claim is for continuous time; dt = 2 ms converges.
FIXTURES = {
    'paper_dt0.05': (0.05, 65.0, 4, 1, False),
    'paper_eta0_dt0.01': (0.01, 65.0, 4, 1, True),
    'two_di_dt0.02': (0.02, 14.0, 4, 2, False),
    'two_di_dt0.002': (0.002, 14.0, 4, 2, True),
}
TYPES = {'/state': 'sensor_msgs/msg/JointState', '/input': 'sensor_msgs/msg/JointState',
         '/status': 'sensor_msgs/msg/JointState', '/design': 'std_msgs/msg/String',
         '/clock': 'rosgraph_msgs/msg/Clock',
         '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}


def fixture(name):
    path = DATA / f'{name}.mcap'
    assert path.stat().st_size < 2_000_000, f'{path.name} is over 2 MB'
    return path


def cli(*args):
    return subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


@pytest.fixture(scope='module')
def analyses():
    """analyze_run of each fixture, once per module (each rebuilds its design)."""
    return {name: analyze_run(fixture(name)) for name in FIXTURES}


@pytest.mark.slow
@pytest.mark.parametrize('name', FIXTURES)
def test_fixture_claims(analyses, name):
    dt, stop, n, m, converges = FIXTURES[name]
    report = analyses[name][0].report
    assert report['design']['n'] == n and report['design']['m'] == m
    assert report['design']['law'] == 'xie_zhou'
    assert report['samples']['states'] == round(stop / dt) + 1
    assert not report['truncated']
    assert report['input_bound']['holds'] and report['input_bound']['max_abs_u'] <= 1.0
    assert report['recompute']['holds']
    assert report['recompute']['max_deviation'] <= RECOMPUTE_TOL
    assert report['recompute']['recomputed'] == report['samples']['states']
    conv = report['convergence']
    assert conv['nonzero_before_T'] and conv['reached_T']
    assert conv['holds'] is converges
    assert (conv['x_T_rel'] <= CONVERGENCE_TOL) is converges
    assert report['all_hold'] is converges


# One fixture per exit code through the command line (each run redoes the analysis and
# the plot); the verdict of every fixture is test_fixture_claims' (all_hold), in process.
@pytest.mark.integration  # runs the ptstab command line
@pytest.mark.parametrize('name', ['paper_eta0_dt0.01', 'two_di_dt0.02'])
def test_cli_json_and_exit_code(name, tmp_path):
    converges = FIXTURES[name][4]
    plot = tmp_path / 'run.png'
    proc = cli('check', fixture(name), '--json', '--plot', plot)
    assert proc.returncode == (0 if converges else 1), proc.stderr
    report = json.loads(proc.stdout)
    assert set(report) >= {'file', 'truncated', 'warning', 'design', 'samples', 'input_bound',
                           'convergence', 'recompute', 'all_hold'}
    assert set(report['design']) >= {'n', 'm', 'gamma0', 'T', 'T_c', 'gamma_c', 'law'}
    assert set(report['input_bound']) >= {'max_abs_u', 'u_max', 'holds'}
    assert set(report['convergence']) >= {'x0_norm', 'x_Tc_rel', 'x_T_rel', 'nonzero_before_T',
                                          'holds'}
    assert set(report['recompute']) >= {'max_deviation', 'holds'}
    assert plot.stat().st_size > 10_000


@pytest.mark.slow
def test_table_and_check_run(capsys):
    assert check_run(fixture('two_di_dt0.002')) == 0
    out = capsys.readouterr().out
    assert 'claim' in out and '| holds' in out and 'all claims hold: yes' in out
    assert check_run(fixture('two_di_dt0.02')) == 1
    out = capsys.readouterr().out
    # 20 ms is too coarse for the continuous-time certificate the controller recorded
    assert 'certified, continuous time' in out and '| NO' in out


@pytest.mark.slow
@pytest.mark.parametrize('name', FIXTURES)
def test_offline_recomputation(name):
    """
    Recompute the logged inputs offline.

    From the logged states, the record's spec, eta and maneuver start.
    """
    log = read_run(fixture(name))
    record = log.designs[-1].design
    law = make_law(Design.from_dict(record), record['eta'])
    x = {round(t * 1e9): v for t, v in zip(log.state.t, log.state.values)}
    seen, worst = set(), 0.0
    for t, u in zip(log.input.t, log.input.values):
        stamp = round(t * 1e9)
        if stamp in seen:
            continue  # repeats: the answer to a re-sent state, or u = 0 after the plant left
        seen.add(stamp)
        u_law, _ = law(t - record['maneuver_start'], x[stamp])
        worst = max(worst, float(np.max(np.abs(u - u_law))))
    assert len(seen) == len(x)
    assert worst <= RECOMPUTE_TOL


@pytest.mark.slow
@pytest.mark.parametrize('name', FIXTURES)
def test_rosbags_reads_every_message(name):
    dt, stop = FIXTURES[name][:2]
    counts = {}
    with AnyReader([fixture(name)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert {t: types[t] for t in TYPES if t in types} == {t: TYPES[t] for t in types if t in TYPES}
    assert set(types) >= {'/state', '/input', '/status', '/design', '/clock'}
    steps = round(stop / dt) + 1
    # A lockstep plant re-sends a state (and its /clock) that was not answered within 0.5 s,
    # e.g. the first one, published the moment the controller's subscription matched.
    assert counts['/status'] == steps and counts['/state'] == counts['/clock']
    assert steps <= counts['/state'] <= steps + 2
    # Inputs: one per state, plus the controller's u = 0 commands after the plant stopped.
    assert steps <= counts['/input'] <= steps + 20
    assert 1 <= counts['/design'] <= 2
    assert counts == read_run(fixture(name)).counts()


def rewrite(src, dst, design=None, tamper=None, drop_before_ns=None):
    """
    Copy a run through McapRunWriter.

    its design records replaced by `design` (one record), input number `tamper[0]` with effort
    tamper[1]; with `drop_before_ns`, without every message received before the first state
    stamped at or after it (as a recorder that matched that late has it).
    """
    log = read_run(src)
    messages = sorted((log_time, topic, data) for topic, records in log.raw.items()
                      for log_time, data in records)
    if drop_before_ns is not None:
        states = log.raw[log.topic('state')]
        first = min(t for t, s in zip((t for t, _ in states), stamps_ns(states))
                    if s >= drop_before_ns)
        messages = [m for m in messages if m[0] >= first]
    designs = [(r.log_time_ns, r.design) for r in log.designs] if design is None else \
        [(messages[0][0], design)]
    writer = McapRunWriter(dst)
    for topic, type_name in log.types.items():
        writer.add_channel(topic, type_name)
    inputs = 0
    for log_time, topic, data in messages:
        while designs and designs[0][0] <= log_time:
            writer.add_design(designs[0][1], designs[0][0])
            designs.pop(0)
        if topic == '/input':
            if tamper is not None and inputs == tamper[0]:
                msg = deserialize_message(data, JointState)
                msg.effort = list(tamper[1])
                msg.position = msg.velocity = [0.0] * len(msg.effort)
                data = serialize_message(msg)
            inputs += 1
        writer.write(topic, data, log_time)
    writer.finish()
    return dst


@pytest.mark.slow   # three checks of a run: `make test`, not `make check`
def test_late_start_is_one_line(tmp_path, capsys):
    """A recording without the maneuver's first second says so; the full recording does not."""
    src = fixture('two_di_dt0.02')
    check_run(src, as_json=True)
    full = json.loads(capsys.readouterr().out)
    assert 'late_start' not in full and full['convergence']['t0'] == 0.0
    check_run(src)
    assert 'late start' not in capsys.readouterr().out
    start_ns = round(read_run(src).designs[-1].design['maneuver_start'] * 1e9)
    path = rewrite(src, tmp_path / 'late.mcap', drop_before_ns=start_ns + 1_000_000_000)
    check_run(path, as_json=True)
    report = json.loads(capsys.readouterr().out)
    late = report['late_start']
    assert set(late) == {'missing_s', 'missing_states', 'dt', 'hint'}
    assert late['missing_s'] == pytest.approx(1.0) and late['missing_states'] == 50
    assert late['dt'] == pytest.approx(0.02) and 'min_subscribers:=2' in late['hint']
    assert report['convergence']['t0'] == pytest.approx(1.0)
    assert report['samples']['states'] == full['samples']['states'] - 50
    check_run(path)
    lines = [line for line in capsys.readouterr().out.splitlines() if 'late start' in line]
    assert lines == [
        'late start: the recording starts 1 s after the maneuver start: about 50 states '
        '(dt = 0.02 s) are missing and x(0) is the first recorded state; to avoid it, '
        + late['hint']]


def one_error_line(proc):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith('ptstab check: error: '), proc.stderr
    return lines[0]


@pytest.mark.integration  # runs the ptstab command line
def test_not_mcap_exits_2(tmp_path):
    path = tmp_path / 'notes.mcap'
    path.write_text('these are not the messages you are looking for\n')
    assert 'not an MCAP file' in one_error_line(cli('check', path))
    with pytest.raises(ValueError, match='not an MCAP file'):
        check_run(path)


@pytest.mark.integration  # runs the ptstab command line
def test_no_design_record_exits_2(tmp_path):
    path = tmp_path / 'bare.mcap'
    writer = McapRunWriter(path)
    writer.add_channel('/state', 'sensor_msgs/msg/JointState')
    msg = JointState(name=['x1'], position=[1.0], velocity=[0.0], effort=[0.0])
    writer.write('/state', serialize_message(msg), 1)
    writer.finish()
    assert "no 'ptstab_design' metadata record" in one_error_line(cli('check', path))


@pytest.mark.integration  # runs the ptstab command line
def test_design_record_without_spec_exits_2(tmp_path):
    path = rewrite(fixture('two_di_dt0.02'), tmp_path / 'foreign.mcap',
                   design={'T': 64.0, 'u_max': 1.0, 'eta': 0.5, 'law': 'bounded_pt'})
    line = one_error_line(cli('check', path))
    assert "has no 'spec'" in line


@pytest.mark.integration  # runs the ptstab command line
def test_other_system_exits_2(tmp_path):
    """States of a 4th-order plant under the design record of a double integrator."""
    other = Design.from_dict({'spec': {'A': [[0.0, 1.0], [0.0, 0.0]], 'B': [[0.0], [1.0]],
                                       'u_max': 1.0, 'omega': {'kind': 'ball', 'D': 1.0}}})
    record = dict(json.loads(other.to_json()), maneuver_start=0.0)
    path = rewrite(fixture('two_di_dt0.02'), tmp_path / 'other.mcap', design=record)
    line = one_error_line(cli('check', path))
    assert 'state messages carry 4 values' in line and 'n = 2' in line
    with pytest.raises(ValueError, match='another system'):
        check_run(path)


@pytest.mark.slow
def test_truncated_run_warns_and_checks(tmp_path, capsys):
    data = fixture('paper_dt0.05').read_bytes()
    path = tmp_path / 'cut.mcap'
    path.write_bytes(data[: int(0.6 * len(data))])
    code = check_run(path, as_json=True)
    captured = capsys.readouterr()
    err = [line for line in captured.err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith('ptstab check: warning: ') and \
        'incomplete' in err[0]
    report = json.loads(captured.out)
    assert report['truncated'] and 0 < report['samples']['states'] < 1301
    # The cut run ends before T: convergence is not reached, what is there holds.
    assert report['convergence']['holds'] is None and report['convergence']['x_T_rel'] is None
    assert report['input_bound']['holds'] and report['recompute']['holds']
    assert code == 0


@pytest.mark.integration  # runs the ptstab command line
def test_tampered_input_exits_1(tmp_path):
    path = rewrite(fixture('two_di_dt0.002'), tmp_path / 'tampered.mcap', tamper=(100, [1.5, 0.0]))
    proc = cli('check', path, '--json')
    assert proc.returncode == 1, proc.stderr
    report = json.loads(proc.stdout)
    assert not report['input_bound']['holds'] and report['input_bound']['max_abs_u'] == 1.5
    assert not report['recompute']['holds'] and not report['all_hold']
    assert report['convergence']['holds']
