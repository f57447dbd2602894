# SPDX-License-Identifier: Apache-2.0
"""
The Python API (ptstab_ros.core: design, simulate, margin) and its documentation.

README's Python block and the examples of docs/api.md and of the docstrings run here, with
their quoted output checked. References: the paths the API wraps (DesignSpec -> Design ->
certified_design, the ROS parameter path of the nodes and of `ptstab`, core.simulate) and,
for V and gamma_bar, the design's P(gamma) solved afresh.
"""
import contextlib
import doctest
import io
import json
import re

from conftest import PAPER_EXAMPLE, REPO
import numpy as np
from paper_reference import A, B
from ptstab_ros import cli
from ptstab_ros.core import api, Ball, design, DesignError, Ellipsoid, margin, PointSet, simulate
from ptstab_ros.core.certificate import certified_design
from ptstab_ros.core.design import DesignSpec
from ptstab_ros.core.params import certified_from_params, load_params_file
import pytest

A2 = [[0.0, 1.0], [0.0, 0.0]]   # a double integrator: quick designs
B2 = [[0.0], [1.0]]
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


@pytest.fixture(scope='module')
def paper():
    return design(A, B, D=1.0)


@pytest.fixture(scope='module')
def di_sampled():
    return design(A2, B2, D=1.0, sample_time=0.01)


def _numbers(text: str) -> list[str]:
    return re.findall(r'[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?', text)


def _agrees(printed: str, quoted: str) -> bool:
    """Tell whether the printed number, rounded to the quoted significant digits, is the quoted."""
    mantissa = quoted.split('e')[0].lstrip('+-').replace('.', '').lstrip('0')
    return float(f'{float(printed):.{max(1, len(mantissa))}g}') == float(quoted)


def readme_python_block() -> str:
    blocks = re.findall(r'^```python\n(.*?)^```', (REPO / 'README.md').read_text(), re.S | re.M)
    assert len(blocks) == 1, 'README should have one python block'
    return blocks[0]


@pytest.mark.slow   # seconds: `make test`, not `make check`
def test_readme_python_block_runs_and_prints_what_it_quotes(tmp_path, monkeypatch):
    """Each `print(...)  # numbers` line prints the quoted numbers (to their digits)."""
    import matplotlib
    matplotlib.use('Agg')
    monkeypatch.chdir(tmp_path)
    code = readme_python_block()
    out = io.StringIO()
    namespace: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(code, 'README.md', 'exec'), namespace)
    printed = out.getvalue().splitlines()
    quotes = [line.split('#', 1)[1] for line in code.splitlines()
              if line.startswith('print(') and '#' in line]
    assert len(quotes) == len(printed) >= 2
    for line, quote in zip(printed, quotes):
        quoted = _numbers(quote.split(':', 1)[0])
        got = _numbers(line)
        assert quoted and len(got) >= len(quoted), (line, quote)
        assert all(_agrees(g, q) for g, q in zip(got, quoted)), (line, quote)
    # the block's design is the one `ptstab design` makes from the paper example's file
    d = namespace['d']
    ref, cert = certified_from_params(load_params_file(str(PAPER_EXAMPLE)))
    assert d.summary() == api.CertifiedDesign.of(ref, cert).summary()
    assert (tmp_path / 'run.png').stat().st_size > 10_000


@pytest.mark.slow   # seconds: `make test`, not `make check`
def test_docs_api_examples_run():
    result = doctest.testfile(str(REPO / 'docs' / 'api.md'), module_relative=False,
                              optionflags=FLAGS)
    assert result.attempted >= 20 and result.failed == 0, result


def test_docstring_examples_run():
    result = doctest.testmod(api, optionflags=FLAGS)
    assert result.attempted >= 8 and result.failed == 0, result


def test_design_A_B_D_is_the_spec_path_and_the_parameter_path(paper):
    """design(A, B, D=1.0) = certified_design(DesignSpec(...)) = the nodes' parameters."""
    d, cert = certified_design(DesignSpec(A=A, B=B, omega=Ball(1.0)))
    assert paper.summary() == api.CertifiedDesign.of(d, cert).summary()
    assert paper.design.to_dict() == d.to_dict()
    p = load_params_file(str(PAPER_EXAMPLE))
    d2, cert2 = certified_from_params(p)
    assert paper.summary() == api.CertifiedDesign.of(d2, cert2).summary()
    # the printed Table 1 (Section 4) for D = 1
    assert int(paper.gamma0 * 1e4) == 856 and paper.T == 64.0 and paper.T_c == 63.8
    # a continuous-time certificate: every key but rho_c (the sampled loop's)
    assert list(paper.summary()) == [k for k in api.DESIGN_KEYS if k != 'rho_c']


def test_design_keywords_are_the_parameters_meaning():
    """T, T_c, gamma0, eta, u_max, schedule, epsilon, omega against the parameter path."""
    cases = [
        ({'T': 20.0, 'T_c': 19.5, 'gamma0': 0.3, 'eta': 1.0, 'u_max': 2.0},
         {'T': 20.0, 'T_c': 19.5, 'gamma0': 0.3, 'eta': 1.0, 'u_max': 2.0}),
        ({'schedule': 'reciprocal'}, {'schedule': 'reciprocal'}),
        ({'epsilon': 1e-6}, {'epsilon': 1e-6}),
        ({'omega': Ellipsoid(np.diag([1.0, 4.0]))},
         {'omega': 'ellipsoid', 'omega_Q': [1.0, 0.0, 0.0, 4.0]}),
        ({'D': 2.0, 'law': 'zhou2020'}, {'D': 2.0, 'law': 'zhou2020'}),
    ]
    for keywords, params in cases:
        got = design(A2, B2, **keywords)
        ref, cert = certified_from_params({'A': [0.0, 1.0, 0.0, 0.0], 'B': [0.0, 1.0], **params})
        assert got.summary() == api.CertifiedDesign.of(ref, cert).summary(), keywords
    # zhou2020 in continuous time without a target: no certificate, as `ptstab design`
    assert got.epsilon_certified is None and got.certificate is None


def test_sampled_design_chooses_eta_as_ptstab_design(di_sampled):
    p = {'A': [0.0, 1.0, 0.0, 0.0], 'B': [0.0, 1.0], 'sample_time': 0.01}
    ref, cert = certified_from_params(p, choose_eta=True)
    assert di_sampled.summary() == api.CertifiedDesign.of(ref, cert).summary()
    assert di_sampled.sample_time == 0.01 and di_sampled.eta <= di_sampled.eta_max


def test_state_space_designs_the_paper_example_as_A_B(paper):
    control = pytest.importorskip('control')
    C = [[1.0, 0.0, 0.0, 0.0]]
    sys = control.ss(A, B, C, [[0.0]])
    assert design(sys, D=1.0).summary() == paper.summary()
    # C and D are ignored: another output map gives the same design
    other = control.ss(A, B, np.eye(4), np.ones((4, 1)))
    assert design(other, D=1.0).summary() == paper.summary()
    with pytest.raises(DesignError, match=r'discrete-time \(dt = 0.1\).*dt = 0'):
        design(control.ss(A, B, C, [[0.0]], dt=0.1))
    with pytest.raises(DesignError, match='either a state-space system or A and B'):
        design(sys, B)


@pytest.mark.parametrize('args, kwargs, match', [
    ((A2,), {}, 'B is missing'),
    ((A2, B2), {'D': 1.0, 'omega': Ball(1.0)}, 'D .* or omega .*, not both'),
    ((A2, B2), {'D': -1.0}, r'D \(radius of the initial ball\) must be a finite number > 0'),
    ((A2, [[0.0], [1.0], [0.0]]), {}, 'B must be 2x'),
    ((A2, B2), {'T': 'soon'}, "T must be a number, got 'soon'"),
    ((A2, B2), {'omega': PointSet([[1.0, 0.0, 0.0]])}, 'omega points must have 2 coordinates'),
    ((A2, B2), {'law': 'pid'}, 'law'),
    (([[1.0, 1.0], [0.0, 0.0]], B2), {}, 'eigenvalue.* 1 with positive real part'),
])
def test_bad_design_input_is_one_clear_line(args, kwargs, match):
    with pytest.raises(DesignError, match=match) as info:
        design(*args, **kwargs)
    assert '\n' not in str(info.value)


def test_simulate_arrays_metrics_and_the_cli(di_sampled, capsys):
    """The arrays are aligned, V and gamma_bar recomputed, the metrics `ptstab simulate`'s."""
    d = di_sampled
    r = simulate(d, [0.6, -0.6], dt=0.01)
    k = r.t.size
    assert r.x.shape == (k, 2) and r.u.shape == r.U.shape == (k, 1)
    assert r.gamma_bar.shape == r.V.shape == (k,) and k == round((d.T + 1) / 0.01) + 1
    assert np.all(np.abs(r.u) <= 1.0) and r.x_norm_T_rel <= d.epsilon_certified
    # V = 2 n gamma_bar x^T P(gamma_bar) x with P solved afresh by the nested PLEs (Theorem 2)
    for i in (0, 150, 700, 940, 960, k - 1):
        g = d.gamma_bar(r.t[i])
        assert r.gamma_bar[i] == pytest.approx(g, rel=1e-10)
        V = 2 * 2 * g * r.x[i] @ d.ple.P(g) @ r.x[i]
        assert r.V[i] == pytest.approx(V, rel=1e-8, abs=1e-300)
    assert r.gamma_bar[-1] == d.gamma_c
    # the same run through `ptstab simulate --A --B --dt` (in process)
    code = cli.main(['simulate', '--A', '[[0,1],[0,0]]', '--B', '[[0],[1]]', '--D', '1',
                     '--dt', '0.01', '--x0', '0.6,-0.6', '--json'])
    assert code == 0
    assert json.loads(capsys.readouterr().out) == r.to_dict()
    assert r.x0 == [0.6, -0.6] and r.x0_source == 'given' and r.dt == 0.01


def test_simulate_continuous_from_the_touching_point(di_sampled):
    r = simulate(di_sampled.design)   # a Design is accepted too
    assert r.dt is None and r.x0_source == 'the point where Omega touches E(gamma0)'
    assert r.x0 == pytest.approx(di_sampled.touching_point().tolist(), abs=0)
    assert r.epsilon_certified is None and 'x_Tc_bound' not in r.to_dict()
    assert r.x_norm_T_rel <= 1e-6


def test_simulate_bad_input(di_sampled):
    with pytest.raises(DesignError, match='x0 must have 2 entries, got 3'):
        simulate(di_sampled, [1.0, 2.0, 3.0])
    with pytest.raises(DesignError, match='dt must be a finite number > 0'):
        simulate(di_sampled, [0.1, 0.1], dt=-1.0)
    with pytest.raises(DesignError, match='expected a design'):
        simulate({'A': A2}, [0.1, 0.1])


def test_plot_and_to_pandas(di_sampled, tmp_path):
    import matplotlib
    matplotlib.use('Agg')
    r = simulate(di_sampled, [0.6, -0.6], dt=0.01)
    fig = r.plot(str(tmp_path / 'run.png'))
    assert len(fig.axes) == 4 and (tmp_path / 'run.png').stat().st_size > 10_000
    pd = pytest.importorskip('pandas')
    frame = r.to_pandas()
    assert isinstance(frame, pd.DataFrame) and list(frame.columns) == [
        'x1', 'x2', 'u1', 'U1', 'gamma_bar', 'V']
    assert np.array_equal(frame.index.to_numpy(), r.t)
    assert np.array_equal(frame['x2'].to_numpy(), r.x[:, 1])


@pytest.mark.slow   # seconds: `make test`, not `make check`
def test_margin_of_the_api_is_ptstab_margin():
    from ptstab_ros.core.conservatism import conservatism
    d = design(A2, B2, D=1.0)
    got = margin(d, [0.5, 0.5], points=10, steps=100).to_dict()
    assert got == conservatism(d.design, [0.5, 0.5], points=10, steps=100).to_dict()
    assert got['T_certified'] == d.T_f and 'T_optimal_x0' in got


def test_ptstab_design_takes_A_and_B_and_infers_n(capsys):
    d = design([[0, 1, 0], [0, 0, 1], [0, 0, 0]], [0, 0, 1], D=0.5)
    for a, b in (('[[0,1,0],[0,0,1],[0,0,0]]', '[[0],[0],[1]]'), ('0,1,0,0,0,1,0,0,0', '0,0,1')):
        # the default file is the paper example (n = 4): n follows from --A and --B
        assert cli.main(['design', '--A', a, '--B', b, '--D', '0.5', '--json']) == 0
        assert json.loads(capsys.readouterr().out) == d.summary()
    assert cli.main(['design', '--B', '0,1', '--json']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'B must have n*m entries (row-major, n = 4), got 2' in err


def test_core_exports_the_functions_not_the_modules():
    import ptstab_ros.core as core
    assert core.design is design and core.simulate is simulate and core.margin is margin
    assert sorted(core.__all__) == sorted(['design', 'simulate', 'margin', 'Ball', 'Ellipsoid',
                                           'PointSet', 'DesignError'])
    for name in core.__all__:
        doc = getattr(core, name).__doc__ or ''
        assert doc.strip(), name
    for func in (design, simulate, margin):
        for section in ('Parameters', 'Returns', 'Raises', 'References', 'Examples'):
            assert f'\n    {section}\n    ' + '-' * len(section) in func.__doc__, (func, section)
