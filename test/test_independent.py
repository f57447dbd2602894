# SPDX-License-Identifier: Apache-2.0
"""
Tests of ptstab_ros.independent and of the independent recompute of `ptstab check`.

References: the paper's explicit P(gamma) of its example (Section 4), the identities of
Theorem 1 (tr(B^T P B) = 2 n gamma, eig(A - B B^T P) = eig(A) - 2 gamma), the exact scaling
law of an integrator chain (P(gamma) = gamma L P(1) L, DESIGN.md) and the recorded fixtures.
"""

import ast
import json
from pathlib import Path

import numpy as np
from ptstab_ros.check import analyze_run, RECOMPUTE_TOL
from ptstab_ros.core.design import Design
from ptstab_ros.core.laws import make_law
from ptstab_ros.independent import IndependentLaw, ROUNDING_FACTOR, select_samples
from ptstab_ros.mcap_reader import read_run
from ptstab_ros.mcap_writer import McapRunWriter
from ptstab_ros.protocol import cdr_stamp_ns
from ptstab_ros.run_loader import load_run
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

DATA = Path(__file__).resolve().parent / 'data'
MODULE = Path(__file__).resolve().parent.parent / 'ptstab_ros' / 'independent.py'
PAPER_A = [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0],
           [0.0, 0.0, -2.0, -2.0]]
PAPER_B = [[0.0], [0.0], [0.0], [1.0]]


def paper_P(g):
    """Return the paper's explicit polynomial P(gamma) of its example (Section 4)."""
    p11 = 127 * g**4 + 252 * g**3 + 248 * g**2 + 120 * g + 28
    p12 = 66 * g**4 + 103 * g**3 + 76 * g**2 + 26 * g + 4
    p13 = 57 * g**3 + 74 * g**2 + 46 * g + 8
    p14 = 2 * g**2 + 2 * g + 1
    p22 = 119 * g**4 + 164 * g**3 + 102 * g**2 + 32 * g + 4
    p23 = 50 * g**3 + 51 * g**2 + 22 * g + 4
    p24 = 4 * g**2 + 3 * g + 1
    p33 = 37 * g**2 + 30 * g + 8
    return np.array([
        [2 * g**3 * p11, 4 * g**2 * p12, 2 * g**2 * p13, 8 * g**2 * p14],
        [4 * g**2 * p12, 4 * g * p22, 4 * g * p23, 8 * g * p24],
        [2 * g**2 * p13, 4 * g * p23, 4 * g * p33, 12 * g * (2 * g + 1)],
        [8 * g**2 * p14, 8 * g * p24, 12 * g * (2 * g + 1), 8 * g]])


def reciprocal_law(A, B, T=10.0, T_c=9.8, gamma0=0.1, eta=0.0):
    spec = {'A': A, 'B': B, 'u_max': 1.0, 'law': 'xie_zhou', 'schedule': 'reciprocal'}
    return IndependentLaw(spec, {'gamma0': gamma0, 'T': T, 'T_c': T_c}, eta)


def test_module_imports_no_design_code():
    """Only numpy and scipy (and the standard library): no ptstab_ros module at all."""
    tree = ast.parse(MODULE.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, 'a relative import'
            names.add(node.module)
    top = {name.split('.')[0] for name in names}
    assert top <= {'__future__', 'bisect', 'copy', 'math', 'typing', 'numpy', 'scipy'}, top


@pytest.mark.parametrize('gamma', [1e-3, 0.0857, 1.0, 43.3, 1e3])
def test_gain_equals_the_papers_explicit_P(gamma):
    law = reciprocal_law(PAPER_A, PAPER_B)
    K, scale, cond = law.gain(gamma)
    exact = np.array(PAPER_B).T @ paper_P(gamma)
    assert np.max(np.abs(K - exact) / scale) < 1e-13
    assert cond < 1e3   # the scaled frame: P is graded from gamma^1 to gamma^7


@pytest.mark.parametrize('gamma', [1e-2, 1.0, 1e2])
def test_theorem1_identities_on_two_inputs(gamma):
    rng = np.random.default_rng(3)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    B = rng.normal(size=(3, 2))
    law = reciprocal_law(A, B)
    D, _, Pz, _, _ = law._frame(gamma)
    P = Pz / D[:, None] / D[None, :]
    # to the rounding the check allows: it grows with cond(P) in the scaled frame (9e6 at
    # gamma = 100 for this pair: a diagonal frame cannot grade a mixed two-input P)
    rel = ROUNDING_FACTOR * 3 * np.finfo(float).eps * np.linalg.cond(Pz)
    assert np.trace(B.T @ P @ B) == pytest.approx(2 * 3 * gamma, rel=rel)
    # The double pole (A's Jordan block) is defective: compare characteristic polynomials.
    closed = np.poly(A - B @ B.T @ P)
    expected = np.poly(np.linalg.eigvals(A) - 2 * gamma)
    assert np.allclose(closed, expected, rtol=rel, atol=rel * np.max(np.abs(expected)))


@pytest.mark.parametrize('gamma', [1e-3, 1e3])
def test_integrator_chain_scaling_law(gamma):
    """P(gamma) = gamma L P(1) L, L = diag(gamma^(n-1), ..., 1): P spans gamma^1..gamma^7."""
    n = 4
    A = np.eye(n, k=1).tolist()
    B = [[0.0]] * (n - 1) + [[1.0]]
    law = reciprocal_law(A, B)
    D1, _, P1z, _, _ = law._frame(1.0)
    P1 = P1z / D1[:, None] / D1[None, :]
    L = np.diag(gamma ** np.arange(n - 1, -1, -1.0))
    exact = np.array(B).T @ (gamma * L @ P1 @ L)
    K, scale, _ = law.gain(gamma)
    assert np.max(np.abs(K - exact) / scale) < 1e-12


def test_select_samples():
    t = np.arange(0.0, 64.0, 0.05)
    pick = select_samples(t, 63.8)
    chosen = t[pick]
    assert np.all(np.isin(t[t < 1.0], chosen))
    assert np.all(np.isin(t[np.abs(t - 63.8) <= 1.0], chosen))
    middle = chosen[(chosen >= 1.0) & (chosen < 62.8)]
    assert middle.size >= 150 and np.max(np.diff(middle)) < 0.5
    assert pick.size >= 200 and np.all(np.diff(pick) > 0)
    assert select_samples(t[:150], 63.8).tolist() == list(range(150))


@pytest.mark.slow
@pytest.mark.parametrize('name', ['paper_dt0.05', 'two_di_dt0.02'])
def test_refined_schedule_recomputed(name):
    record = read_run(DATA / f'{name}.mcap').designs[-1].design
    law = IndependentLaw(record['spec'], record, record['eta'])
    assert law.gamma_c == pytest.approx(record['gamma_c'], rel=1e-12)
    assert law.T_f == pytest.approx(record['T_f'], rel=1e-13)
    assert law.closure < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize('name', ['paper_dt0.05', 'two_di_dt0.02'])
def test_independent_recompute_holds_on_fixtures(name):
    report = analyze_run(DATA / f'{name}.mcap')[0].report
    ind = report['independent_recompute']
    dt = {'paper_dt0.05': 0.05, 'two_di_dt0.02': 0.02}[name]
    T_c = report['design']['T_c']
    # all of the first second and of [T_c - 1, T_c + 1], and at least 200 in all
    assert ind['count'] >= max(200, round(1 / dt) + round(2 / dt))
    assert ind['holds'] and ind['max_ratio'] <= 1.0
    assert ind['max_deviation'] < 1e-11
    if name == 'paper_dt0.05':
        # information only: the two_di fixtures' status carries another gamma_bar (4.2 at
        # t = 0.02 s where the schedule is at 0.331), while their inputs are the law's
        assert ind['gamma_bar_status_rel_deviation'] < 1e-11
    assert ind['T_f_rel_deviation'] < 1e-13 and T_c < report['design']['T']


def _with_inputs_of(src, dst, law, start_ns):
    """Copy run `src` with every input replaced by law(t, x) on the logged state."""
    log = read_run(src)
    states = {cdr_stamp_ns(data): deserialize_message(data, JointState).position
              for _, data in log.raw[log.topic('state')]}
    writer = McapRunWriter(dst)
    for topic, type_name in log.types.items():
        writer.add_channel(topic, type_name)
    designs = [(r.log_time_ns, r.design) for r in log.designs]
    messages = sorted((t, topic, data) for topic, records in log.raw.items()
                      for t, data in records)
    for log_time, topic, data in messages:
        while designs and designs[0][0] <= log_time:
            log_time_ns, record = designs.pop(0)
            writer.add_design(record, log_time_ns)
        if topic.endswith('input'):
            msg = deserialize_message(data, JointState)
            stamp = cdr_stamp_ns(data)
            if stamp in states and any(msg.effort):
                x = np.array(states[stamp])
                msg.effort = law((stamp - start_ns) * 1e-9, x)[0].tolist()
                data = serialize_message(msg)
        writer.write(topic, data, log_time)
    writer.finish()
    return dst


@pytest.mark.slow
def test_planted_table_bug_caught_by_the_independent_recompute(tmp_path, monkeypatch):
    """
    One Chebyshev coefficient of the run table off, in the controller and in the check.

    The recording's inputs come from the perturbed table (the controller's bug); the check's
    rebuilt design has the same bug (same code), so today's recompute agrees with the log to
    rounding while the independent recompute, which shares no code with the table, fails.
    """
    original = Design._build_run_table

    def planted(self):
        original(self)
        coefs = self.run_table.coefs
        # the last piece is t near 0 (s = ln(T - t)); column 1 is the first gain entry
        coefs[-1, 2, 1] += 1e-6 * np.max(np.abs(coefs[-1, :, 1]))
    monkeypatch.setattr(Design, '_build_run_table', planted)
    src = DATA / 'two_di_dt0.02.mcap'
    record = read_run(src).designs[-1].design
    buggy = Design.from_dict(record)
    start_ns = load_run(src).last.start_ns
    path = _with_inputs_of(src, tmp_path / 'buggy.mcap', make_law(buggy, record['eta']),
                           start_ns)
    report = analyze_run(path)[0].report
    assert report['recompute']['holds'] and report['recompute']['max_deviation'] <= RECOMPUTE_TOL
    ind = report['independent_recompute']
    assert ind['holds'] is False and ind['max_ratio'] > 1.0
    assert ind['at_t'] < 1.0 and not report['all_hold']
    json.dumps(report)   # the JSON of `ptstab check --json`

    # Without the bug the same rewritten recording holds (the rewrite itself is sound).
    monkeypatch.setattr(Design, '_build_run_table', original)
    clean = _with_inputs_of(src, tmp_path / 'clean.mcap',
                            make_law(Design.from_dict(record), record['eta']), start_ns)
    assert analyze_run(clean)[0].report['independent_recompute']['holds']


def test_song2017_is_not_recomputed():
    spec = {'A': PAPER_A, 'B': PAPER_B, 'u_max': 1.0, 'law': 'song2017',
            'schedule': 'refined'}
    from ptstab_ros.independent import NotRecomputable
    with pytest.raises(NotRecomputable, match='song2017'):
        IndependentLaw(spec, {'gamma0': 0.1, 'T': 10.0, 'T_c': 9.8}, 5.0)


@pytest.mark.slow
@pytest.mark.parametrize('index', [0, 2, 6])
def test_gain_in_random_coordinates_is_within_the_rounding_allowance(index):
    """
    B^T P(gamma) against a 60-digit reference on plants in random coordinates.

    The reference: P = Y - X from the paper's Lyapunov forms at 60 digits
    (test/mp_reference.py, no scipy). Plants A = S J S^-1 (test/general_plants.py, cond(S)
    10-1e3): a diagonal frame cannot grade their P (cond(P_z) up to 7e16 at these gammas),
    which is what ROUNDING_FACTOR n eps cond(P_z) of the check's tolerance allows for;
    measured (2026-12-25) at most 1.4 of those units at these 6 gammas on each of the first 7
    plants (the allowance is 100; the 8th is not solvable there: the next test).
    """
    import general_plants as GP
    import mp_reference as R
    import mpmath as mp
    A, B = GP.plant(*GP.CASES[index])
    n = A.shape[0]
    law = reciprocal_law(A.tolist(), B.tolist(), gamma0=1.0)
    R.DIGITS = 60
    for gamma in np.geomspace(1.0, 300.0, 6):
        K, scale, cond = law.gain(float(gamma))
        with mp.workdps(60):
            exact = B.T @ np.array(R.P_mp(A, B, float(gamma)).tolist(), dtype=float)
        units = np.max(np.abs(K - exact) / scale) / (n * np.finfo(float).eps * cond)
        assert units <= ROUNDING_FACTOR, (gamma, units, cond)


def test_a_plant_no_diagonal_frame_grades_is_not_solved_at_large_gamma():
    """
    The 7-state plant of general_plants.CASES[7] (cond(S) = 1e3): scipy finds no P(gamma).

    The frames are continued from gamma = ||A||_2 = 207 (inflated by cond(S)), where scipy's
    Riccati solver refuses in every diagonal frame (the normalized pair is numerically
    uncontrollable; directly from the plant's coordinates it solves up to gamma = 10 with
    cond(P_z) = 2e15, and refuses at 30 and 100). That is NotSolved naming the gamma, an
    ArithmeticError: not the LinAlgError it was, nor a ValueError, which `ptstab check`
    reads as a bad file. The refined schedule needs psi_f up to gamma = 1e8 gamma0.
    """
    import general_plants as GP
    from ptstab_ros.core.design import Ball, DesignSpec
    from ptstab_ros.independent import NotSolved
    A, B = GP.plant(*GP.CASES[7])
    law = reciprocal_law(A.tolist(), B.tolist(), gamma0=1.0)
    with pytest.raises(NotSolved, match=r'P\(gamma\) at gamma = 207\.\d+ is not solvable') \
            as caught:
        law.gain(1.0)
    assert not isinstance(caught.value, (ValueError, np.linalg.LinAlgError))
    assert caught.value.gamma == pytest.approx(np.linalg.norm(A, 2))
    design = Design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0))
    spec = {'A': A.tolist(), 'B': B.tolist(), 'u_max': 1.0, 'law': 'xie_zhou',
            'schedule': 'refined'}
    results = {'gamma0': design.gamma0, 'T': design.T, 'T_c': design.T_c,
               'delta_c': design.delta_c}
    with pytest.raises(NotSolved, match='is not solvable in double precision'):
        IndependentLaw(spec, results, 5.0)


def test_inputs_the_recompute_cannot_solve_are_not_compared(monkeypatch, capsys):
    """
    `ptstab check` counts such inputs as not compared: no verdict, not a refusal of the file.

    The law's gain is refused above a gamma inside the fixture's range (some inputs
    compared, the rest not), then the solver at every gamma (the refined schedule cannot be
    recomputed: nothing compared, not verified). The other claims, and the exit code, are
    those of the full recompute.
    """
    from ptstab_ros.check import check_run
    import ptstab_ros.independent as independent
    src = DATA / 'two_di_dt0.02.mcap'
    full = analyze_run(src)[0].report
    assert full['independent_recompute']['not_compared'] == 0
    original = independent.IndependentLaw.gain

    def refusing(self, gamma):
        if gamma > 1.0:
            raise independent.NotSolved(gamma, 'P(gamma)', 'refused by the test')
        return original(self, gamma)
    monkeypatch.setattr(independent.IndependentLaw, 'gain', refusing)
    report = analyze_run(src)[0].report
    ind = report['independent_recompute']
    total = full['independent_recompute']['count']
    assert 0 < ind['count'] < total and ind['count'] + ind['not_compared'] == total
    assert ind['not_compared_from_gamma'] > 1.0 and ind['holds'] is True
    assert 'refused by the test' in ind['not_compared_reason']
    assert report['all_hold'] == full['all_hold']
    assert check_run(src) == (0 if full['all_hold'] else 1)
    assert 'not compared (P(gamma) not solvable in double precision from gamma' \
        in capsys.readouterr().out
    monkeypatch.setattr(independent.IndependentLaw, 'gain', original)

    def never(self, gamma, D):
        raise independent.NotSolved(gamma, 'P(gamma)', 'refused by the test')
    monkeypatch.setattr(independent.IndependentLaw, '_solve', never)
    report = analyze_run(src)[0].report
    ind = report['independent_recompute']
    assert ind['count'] == 0 and ind['holds'] is None and ind['not_compared'] == total
    assert ind['reason'].startswith('not verified: ')
    assert report['all_hold'] == full['all_hold']
    json.dumps(report)


@pytest.mark.slow
def test_a_run_of_that_plant_passes_ptstab_check_with_the_recompute_not_verified(tmp_path):
    """
    The same plant's loop certified at 20 ms: `ptstab check` exits 0, the recompute unverified.

    Before NotSolved the check refused the file (exit 2, "independent recompute: Failed to
    find a finite solution"). The run itself is checked as any other: every input against
    the law, the certified epsilon at T, the envelope.
    """
    import subprocess
    import sys

    import general_plants as GP
    import loop_runs
    from ptstab_ros.core import certificate as C
    from ptstab_ros.core.design import Ball, DesignSpec
    from ptstab_ros.core.simulate import simulate
    A, B = GP.plant(*GP.CASES[7])
    dt = 0.02
    design, cert = C.certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0), eta=5.0), dt)
    x0 = np.zeros(design.n)
    x0[0] = 0.5
    sim = simulate(design, x0, dt=dt, t_end=design.T + 1.0)
    path = loop_runs.write_loop_mcap(tmp_path / 'general.mcap', design, cert, sim, dt)
    result = subprocess.run([sys.executable, '-m', 'ptstab_ros.cli', 'check', '--json',
                             str(path)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    report = json.loads(result.stdout)
    assert report['all_hold'] and report['recompute']['holds']
    assert report['convergence']['holds'] and report['envelope']['holds']
    ind = report['independent_recompute']
    assert ind['holds'] is None and ind['count'] == 0 and ind['not_compared'] > 0
    assert ind['reason'].startswith('not verified: P(gamma) at gamma = ')
