# SPDX-License-Identifier: Apache-2.0
"""`ptstab`: design, simulate, reproduce the paper, check and replay recorded runs."""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
from typing import Sequence
import warnings

import numpy as np

from .core.api import certificate_keys
from .core.design import Ball, Design, DesignSpec, LAWS
from .core.params import load_params_file, parse_value, spec_from_params, x0_from_params
from .core.system import DesignError
from .param_schema import ParameterError, schema
from .progress import DesignProgress, stderr_sink, THRESHOLD_ENV, threshold_from_env, THRESHOLD_S

__all__ = ['main', 'default_params_file', 'PAPER']

# The paper's Table 1 (Section 4): what `reproduce` runs and prints beside its own values.
PAPER = {
    'D': [1, 2, 3, 4],
    'gamma0': [0.0856, 0.0466, 0.0320, 0.0244],
    'T_f': [63.74, 107.38, 149.97, 191.85],
    'T': [64, 108, 150, 192],
    'T_c': [63.8, 107.8, 149.8, 191.8],
}


class UsageError(ValueError):
    """Bad command-line input (exit code 2)."""


# What `--param` may set: the parameters a parameter file gives the nodes these commands stand
# in for, the controller's and the plant's (x0), checked by the schema.
_PARAMETERS = {**schema().node('plant'), **schema().node('controller')}


def default_params_file() -> str:
    """config/paper_example.yaml: from the installed share directory, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        path = Path(get_package_share_directory('ptstab_ros')) / 'config' / 'paper_example.yaml'
        if path.is_file():
            return str(path)
    except Exception:  # noqa: BLE001 - no ament index: fall back to the source tree
        pass
    return str(Path(__file__).resolve().parents[1] / 'config' / 'paper_example.yaml')


def _params(args) -> dict:
    p = load_params_file(args.params_file or default_params_file(), 'controller')
    for name in ('D', 'gamma0', 'eta', 'T', 'T_c', 'sample_time', 'epsilon'):
        value = getattr(args, name, None)
        if value is not None:
            p[name] = value
    if getattr(args, 'law', None):
        p['law'] = args.law
    if getattr(args, 'schedule', None):
        p['schedule'] = args.schedule
    if getattr(args, 'x0', None):
        p['x0'] = parse_value(args.x0)
    given = {'x0'} if getattr(args, 'x0', None) else set()
    for name in ('A', 'B'):
        if getattr(args, name, None):
            p[name] = parse_value(getattr(args, name))
            given.add(name)
    for item in getattr(args, 'param', None) or []:
        if '=' not in item:
            raise UsageError(f'--param expects NAME=VALUE, got {item!r}')
        name, value = (part.strip() for part in item.split('=', 1))
        param = _PARAMETERS.get(name)
        if param is None:
            raise UsageError(f'--param {item}: no parameter {name!r}; the parameters are: '
                             f"{', '.join(sorted(_PARAMETERS, key=str.lower))}")
        try:
            p[name] = param.check(parse_value(value))
        except ParameterError as exc:
            raise UsageError(f'--param {item}: {exc}') from None
        given.add(name)
    if given & {'A', 'B'}:
        # another plant: n follows from A and B, and the file's x0 was for the file's plant
        for name in {'n', 'x0'} - given:
            p.pop(name, None)
    return p


def _progress(total: float, desc: str, enable: bool):
    """Return a tqdm bar on stderr advanced to a time value; a no-op when not wanted."""
    if not enable:
        return None, lambda t: None
    from tqdm import tqdm
    bar = tqdm(total=round(total, 3), desc=desc, unit='s', file=sys.stderr, leave=False,
               bar_format='{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s [{elapsed}]')

    def update(t):
        bar.n = min(round(float(t), 3), bar.total)
        bar.refresh()
    return bar, update


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


# --- commands ----------------------------------------------------------------------------------
def _certified(args, p: dict):
    """(Design, Certificate) of the parameters; eta chosen for a sampled loop without --eta."""
    from .core.params import certified_from_params
    given = args.eta is not None or any(item.split('=', 1)[0].strip() == 'eta'
                                        for item in (getattr(args, 'param', None) or []))
    return certified_from_params(p, choose_eta=not given and float(p.get('sample_time') or 0) > 0)


def _certificate_keys(d: Design, cert) -> dict:
    """Return the JSON keys of the certificate (ptstab design and simulate)."""
    return certificate_keys(d.eta, cert)


def cmd_design(args) -> int:
    d, cert = _certified(args, _params(args))
    out = d.summary()
    out.update(_certificate_keys(d, cert))
    if args.json:
        print(json.dumps(out))
    else:
        print(f'design for n = {d.n}, m = {d.m} ({d.law}, {d.schedule} schedule, eta = {d.eta:g})')
        for key, value in out.items():
            print(f'  {key:<11} {_fmt(value)}')
        print(
            f'  certified bound T > {d.bound:.6g}; largest admissible gamma0 = {d.gamma0_max:.6g}'
        )
        if cert is not None:
            rate = (f'sampled at dt = {cert.sample_time:g} s' if cert.sample_time
                    else 'continuous time')
            print(f'  certified ||x(T)|| <= {cert.epsilon_certified:.3g} ||x(0)|| ({rate}; '
                  f'||x(T_c)|| <= {cert.x_Tc_bound:.3g} ||x(0)||)'
                  + (f'; eta <= {cert.eta_max:g} certified' if cert.eta_max is not None else ''))
    return 0


def cmd_simulate(args) -> int:
    p = _params(args)
    if args.dt is not None and args.sample_time is None:
        p['sample_time'] = args.dt      # --dt alone: the design certified for that rate
    dt = args.dt if args.dt is not None else (args.sample_time or None)
    d, cert = _certified(args, p)
    x0_source = 'given'
    if 'x0' in p and np.size(p['x0']):
        x0 = x0_from_params(p, d.n)
    else:
        x0, x0_source = d.touching_point(), 'the point where Omega touches E(gamma0)'
        if not args.json:
            print(f'no x0 given: starting from {x0_source}, x0 = {x0.tolist()}', file=sys.stderr)
    from .core.simulate import simulate
    t_end = args.t_end if args.t_end is not None else d.T + 1.0
    bar, update = _progress(t_end, 'simulate',
                            not (args.json or args.quiet) and sys.stderr.isatty())
    res = simulate(d, x0, t_end=t_end, dt=dt, progress=update)
    if bar is not None:
        bar.close()
    out = {k: res.metrics[k] for k in ('u_max', 'E_u', 'x_norm_T', 'x_norm_T_rel')}
    out.update(x0=x0.tolist(), x0_source=x0_source)
    out.update(_certificate_keys(d, cert))
    out.update(T=d.T, T_c=d.T_c, gamma_c=d.gamma_c)
    if not d.method.law_class.saturated:
        out.update(U_max=res.metrics['U_max'], E_U=res.metrics['E_U'])
    if args.plot:
        from .plots import plot_run

        plot_run(
            args.plot,
            res.t,
            res.x,
            res.u,
            res.gamma_t,
            res.gamma_bar,
            T=d.T,
            T_c=d.T_c,
            U=res.U,
            u_max=d.system.u_max,
            title=f'{res.law}: n = {d.n}, T = {d.T:g}',
        )
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f'{res.law}: T = {d.T:g}, T_c = {d.T_c:g}, gamma0 = {d.gamma0:.6g}, x0 = {x0.tolist()}'
        )
        for key, value in out.items():
            if isinstance(value, float):
                print(f'  {key:<9} {value:.6g}')
        print(f"  ||x(T)||/||x0|| = {res.metrics['x_norm_T_rel']:.3e}, time saturated "
              f"{res.metrics['time_saturated']:.3g} s")
        if cert is not None:
            rate = f'dt = {cert.sample_time:g} s' if cert.sample_time else 'continuous time'
            print(f'  certified ||x(T)||/||x0|| <= {cert.epsilon_certified:.3e} ({rate})')
        if args.plot:
            print(f'  figure: {args.plot}')
    return 0


def _reproduce_case(D: int, gamma0: float, A, B):
    from .core.simulate import simulate
    d = Design(DesignSpec(A=A, B=B, u_max=1.0, omega=Ball(float(D)), gamma0=gamma0, eta=5.0,
                          schedule='refined', law='xie_zhou'))
    x0 = (D / 2.0) * np.array([1.0, -1.0, 1.0, -1.0])
    ours = simulate(d, x0, t_end=d.T + 1.0)
    # Song et al.'s law on the same design (same gamma0, T, T_c): its own design record.
    song = simulate(d.with_law('song2017'), x0)
    return d, ours, song


def _figure_delta(path: str, d) -> str:
    """Figure 1 from a design of the paper's plant (delta does not depend on D)."""
    from .plots import plot_delta
    gam = np.logspace(-3, 4, 400)
    stats = np.array([[h.delta, h.trace, h.trace_sq]
                      for h in (d.ple.h_stats(1.0 / g) for g in gam)])
    return plot_delta(path, gam, stats[:, 0], d.method.f(stats), d.delta_c)


def _figure_runs(path: str, runs, labels, song: bool) -> str:
    """Figure 2 (this paper's law) or 3 (Song et al.'s) from the four runs."""
    from .plots import plot_responses, plot_song
    if song:
        return plot_song(path, runs, labels)
    return plot_responses(path, runs, labels,
                          title="This paper's controller, x0 = (D/2)(1, -1, 1, -1)")


def cmd_reproduce(args) -> int:
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f'cannot create output directory {out_dir}: {exc.strerror}') from None
    p = load_params_file(default_params_file(), 'controller')
    spec = spec_from_params(p)
    A, B = np.asarray(spec.A), np.asarray(spec.B)
    show = not args.json and sys.stderr.isatty()
    # --D: the columns of those D only (all four by default); PAPER's values of those columns.
    columns = ([PAPER['D'].index(D) for D in sorted(set(args.D))] if args.D
               else range(len(PAPER['D'])))
    paper = {key: [values[i] for i in columns] for key, values in PAPER.items()}
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing

    from tqdm import tqdm
    # The four cases are independent: one process per core (2 here), results in D order.
    workers = max(1, min(len(paper['D']), os.cpu_count() or 1))
    with (
        ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context('fork')) as pool,
        tqdm(total=len(paper['D']), desc='reproduce', file=sys.stderr, disable=not show) as bar,
    ):
        futures = [pool.submit(_reproduce_case, D, g0, A, B)
                   for D, g0 in zip(paper['D'], paper['gamma0'])]
        cases = []
        figures = []
        for fut in futures:
            cases.append(fut.result())
            bar.update(1)
            if len(cases) == 1:   # Figure 1 needs one design: drawn while the runs go on
                figures.append(pool.submit(_figure_delta, str(out_dir / FIGURES[0]),
                                           cases[0][0]))
        labels = [f'D = {c[0].spec.omega.D:g} (T = {c[0].T:g})' for c in cases]
        figures += [pool.submit(_figure_runs, str(out_dir / FIGURES[k]),
                                [c[k] for c in cases], labels, k == 2) for k in (1, 2)]
        for fig in figures:
            fig.result()
    designs = [c[0] for c in cases]
    res = {
        'D': paper['D'],
        'gamma0': [d.gamma0 for d in designs],
        'gamma0_max': [d.gamma0_max for d in designs],
        'T_f': [d.T_f for d in designs],
        'T': [d.T for d in designs],
        'T_c': [d.T_c for d in designs],
        'gamma_c': [d.gamma_c for d in designs],
        'delta_c': designs[0].delta_c,
        'u_max': [c[1].metrics['u_max'] for c in cases],
        'E_u': [c[1].metrics['E_u'] for c in cases],
        'U2_max': [c[2].metrics['U_max'] for c in cases],
        'E_U2': [c[2].metrics['E_U'] for c in cases],
        'x_norm_T_rel': [c[1].metrics['x_norm_T_rel'] for c in cases],
    }
    _write_tables(out_dir, res, paper)
    (out_dir / 'reproduce.json').write_text(json.dumps(res, indent=1))
    if args.json:
        keys = ('D', 'gamma0', 'T_f', 'T', 'T_c', 'gamma_c', 'delta_c', 'u_max', 'E_u',
                'U2_max', 'E_U2')
        print(json.dumps({k: res[k] for k in keys}))
    else:
        print((out_dir / 'tables.md').read_text())
        print(f"figures: {', '.join(str(out_dir / f) for f in FIGURES)}")
    return 0


FIGURES = ('fig1_delta.png', 'fig2_xie_zhou.png', 'fig3_song.png')


def _write_tables(out_dir: Path, res: dict, paper: dict) -> None:
    cols = range(len(res['D']))
    row = lambda name, vals: f'| {name} | ' + ' | '.join(vals) + ' |'  # noqa: E731
    header = ['| | ' + ' | '.join(f'D = {D}' for D in res['D']) + ' |',
              '|---|' + '---|' * len(res['D'])]
    lines = [
        '## Table 1: settings for each D (paper | this implementation)',
        '',
        *header,
        row('beta', [f'{D / 2:g}' for D in res['D']]),
        row('gamma0 (paper, used)', [f'{g:.4f}' for g in paper['gamma0']]),
        row('largest admissible gamma0', [f'{g:.6f}' for g in res['gamma0_max']]),
        row('T_f(gamma0)', [f'{paper["T_f"][i]:.2f} \\| {res["T_f"][i]:.4f}' for i in cols]),
        row('T', [f'{paper["T"][i]} \\| {res["T"][i]:g}' for i in cols]),
        row('T_c', [f'{paper["T_c"][i]} \\| {res["T_c"][i]:g}' for i in cols]),
        row('gamma_c', [f'withheld \\| {res["gamma_c"][i]:.4f}' for i in cols]),
        '',
        f'delta_c = {res["delta_c"]:.6f} (the paper withholds it; approached as gamma -> '
        'infinity)',
        '',
        '## Table 2: saturated input of this paper vs the unconstrained command U2 of Song et al.',
        '',
        '(the paper withholds these values; its text: U2_max < u_max for D = 1, comparable for'
        ' D = 2, U2_max > 1 for D = 3, 4)',
        '',
        *header,
        row('u_max', [f'{v:.4f}' for v in res['u_max']]),
        row('U2_max', [f'{v:.4f}' for v in res['U2_max']]),
        row('E_u', [f'{v:.4f}' for v in res['E_u']]),
        row('E_U2', [f'{v:.4f}' for v in res['E_U2']]),
        row('\\|\\|x(T)\\|\\| / \\|\\|x(0)\\|\\|', [f'{v:.2e}' for v in res['x_norm_T_rel']]),
        '',
    ]
    (out_dir / 'tables.md').write_text('\n'.join(lines))


def cmd_margin(args) -> int:
    from .core.conservatism import conservatism, EPSILON, stretched_run
    p = _params(args)
    d = Design(spec_from_params(p))
    x0 = x0_from_params(p, d.n) if 'x0' in p else None
    epsilon = args.epsilon if args.epsilon is not None else float(p.get('epsilon') or EPSILON)
    if args.points < 1 or args.steps < 1:
        raise UsageError(f'--points and --steps must be >= 1, got {args.points} and {args.steps}')
    res = conservatism(d, x0, epsilon=epsilon, points=args.points, steps=args.steps)
    out = res.to_dict()
    o = res.observed
    if args.plot:
        from .plots import plot_margin
        runs = []
        for name, T in (('T_certified', res.T_certified), ('T_observed', o.T_observed)):
            t, x, _ = stretched_run(d, T, o.worst_point)
            runs.append((f'worst point, schedule for {name} = {T:.4g} s', t, x, T))
        optimal = [('worst point', res.optimal)]
        if res.optimal_x0 is not None:
            optimal.append(('x0', res.optimal_x0))
        plot_margin(args.plot, runs, optimal, epsilon=o.epsilon, u_max=d.system.u_max,
                    title=f'{d.law}, n = {d.n}: certified {res.T_certified:.4g} s, observed'
                          f' {o.T_observed:.4g} s, time-optimal >= {res.optimal.lower:.4g} s')
    if args.json:
        print(json.dumps(out))
        return 0
    r = out['ratios']
    law = f'{d.law}, {d.schedule} schedule, eta = {d.eta:g}'
    print(f'conservatism of the certificate for n = {d.n}, m = {d.m} ({law}),'
          f' epsilon = {o.epsilon:g}')
    what = d.method.bound(d.schedule)[1]
    print(
        f'  T_certified   {res.T_certified:<10.6g} certified bound ({what}); the design runs T = '
        f'{d.T:g}'
    )
    print(f'  T_theorem2    {res.T_theorem2:<10.6g} Theorem 2 (reciprocal schedule)')
    print(
        f"  T_observed    {o.T_observed:<10.6g} smallest stretched T' with ||x(T')|| <= epsilon "
        '||x(0)||'
        f' on {o.points} boundary points ({o.T_fail:.6g} fails)'
    )
    print(
        f'  T_optimal     {res.optimal.lower:<10.6g} time-optimal lower bound, worst point '
        '(achieved'
        f' {res.optimal.upper:.6g} with {res.optimal.steps} ZOH steps)'
    )
    if res.optimal_x0 is not None:
        print(
            f'  T_optimal_x0  {res.optimal_x0.lower:<10.6g} the same for x0 = {x0.tolist()} '
            '(achieved'
            f' {res.optimal_x0.upper:.6g})'
        )
    print(f"  worst point   [{', '.join(f'{v:.4f}' for v in o.worst_point)}]"
          f' (||x(T_observed)|| / ||x(0)|| = {o.worst_ratio:.3g})')
    print(f"  ratios        T_certified/T_observed = {r['certified_observed']:.3g},"
          f" T_observed/T_optimal = {r['observed_optimal']:.3g},"
          f" T_certified/T_optimal = {r['certified_optimal']:.3g}")
    if args.plot:
        print(f'  figure: {args.plot}')
    return 0


def cmd_check(args) -> int:
    from .check import check_run
    return check_run(args.run, as_json=args.json, plot=args.plot)


def cmd_replay(args) -> int:
    from .replay import replay_run
    return replay_run(args.run, params=args.param or [], timeout=args.timeout)


# --- parser ------------------------------------------------------------------------------------
def _design_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        '--params-file', help='ROS 2 parameter YAML (ros__parameters); default: the paper example'
    )
    p.add_argument('--A', help="state matrix, rows as a list ('[[0,1],[0,0]]') or row-major"
                               " ('0,1,0,0'); n follows from it")
    p.add_argument('--B', help="input matrix, rows as a list ('[[0],[1]]') or row-major n*m"
                               " ('0,1': one column)")
    p.add_argument('--D', type=float, help='radius of the initial ball')
    p.add_argument('--gamma0', type=float, help='gamma(0) (0: the largest admissible)')
    p.add_argument('--eta', type=float, help='feedback factor eta >= 0')
    p.add_argument('--T', type=float, help='prescribed time (0: automatic)')
    p.add_argument('--T_c', type=float, help='truncation time (0: T - margin)')
    p.add_argument('--schedule', help='refined | reciprocal')
    p.add_argument('--x0', help='initial state, e.g. 1,-1,1,-1')
    p.add_argument('--param', action='append', metavar='NAME=VALUE',
                   help="any parameter of the file, e.g. --param 'B=[0,0,0,1]' (repeatable)")


def _certificate_options(p: argparse.ArgumentParser) -> None:
    p.add_argument('--sample-time', type=float, metavar='DT',
                   help='certify the zero-order-hold loop at this sample time in s (T_c, and eta'
                        ' when --eta is not given, chosen for it); 0: continuous time')
    p.add_argument('--epsilon', type=float,
                   help='certified target ||x(T)|| <= epsilon ||x(0)|| (T_c, and T when'
                        ' automatic, chosen for it)')


def _quiet_option(p: argparse.ArgumentParser) -> None:
    p.add_argument('--quiet', action='store_true',
                   help='no progress on stderr (a design that takes more than '
                        f'{THRESHOLD_S:g} s reports its phases; ${THRESHOLD_ENV} sets the delay)')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='ptstab', description=__doc__)
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser(
        'design', help='the certified design (gamma0, delta_c, T_f, T, T_c, gamma_c)'
    )
    _design_options(p)
    p.add_argument('--law', help='|'.join(LAWS))
    _certificate_options(p)
    p.add_argument('--json', action='store_true', help='print one JSON object')
    _quiet_option(p)
    p.set_defaults(func=cmd_design)
    p = sub.add_parser('simulate', help="offline closed loop and the paper's metrics")
    _design_options(p)
    p.add_argument('--law', help='|'.join(LAWS))
    p.add_argument('--dt', type=float,
                   help='sampled loop with zero-order hold (default: continuous time); alone,'
                        ' also the sample time the design is certified for')
    _certificate_options(p)
    p.add_argument('--t-end', type=float, help='end time (default T + 1)')
    p.add_argument('--json', action='store_true')
    p.add_argument('--plot', metavar='FILE.png', help='figure of ||x||, u and gamma_bar')
    _quiet_option(p)
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser('reproduce', help="the paper's Tables 1-2 and Figures 1-3")
    p.add_argument('--out', required=True, help='output directory')
    p.add_argument('--json', action='store_true')
    _quiet_option(p)
    p.add_argument('--D', type=int, action='append', choices=PAPER['D'],
                   help="only this column of the paper's tables (repeatable; default: all)")
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser(
        'margin', help='certified T vs the T the law needs vs the time-optimal limit'
    )
    _design_options(p)
    p.add_argument(
        '--epsilon',
        type=float,
        help="target ||x(T')|| <= epsilon ||x(0)|| (default: the file's epsilon, else 1e-6)",
    )
    p.add_argument(
        '--points', type=int, default=200, help='boundary points of Omega to test (default 200)'
    )
    p.add_argument('--steps', type=int, default=1000,
                   help='piecewise-constant input intervals of the time-optimal LP (default 1000)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument(
        '--plot',
        metavar='FILE.png',
        help='figure: ||x|| of the worst point for T_certified and T_observed, '
        'time-optimal inputs',
    )
    _quiet_option(p)
    p.set_defaults(func=cmd_margin)
    p = sub.add_parser('check', help="verify the paper's claims on a recorded run (MCAP)")
    p.add_argument('run', help='RUN.mcap')
    p.add_argument('--json', action='store_true')
    p.add_argument('--plot', metavar='FILE.png')
    p.set_defaults(func=cmd_check)
    p = sub.add_parser(
        'replay', help='feed a recorded state stream to a live controller and compare inputs'
    )
    p.add_argument('run', help='RUN.mcap')
    p.add_argument('--param', action='append', metavar='NAME=VALUE',
                   help='override a controller parameter for the replay (repeatable)')
    p.add_argument(
        '--timeout', type=float, default=120.0, help='seconds to wait for the controller'
    )
    p.set_defaults(func=cmd_replay)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # A near-singular solve inside the frames is judged by the design's own checks, which
    # refuse by name; the warning would only add lines to a one-line answer.
    from .core.ple import PerturbedSolveWarning
    warnings.simplefilter('ignore', PerturbedSolveWarning)
    progress = DesignProgress(stderr_sink(f'ptstab {args.command}'), threshold_from_env(),
                              enabled=not getattr(args, 'quiet', False))
    try:
        with progress:
            return int(args.func(args) or 0)
    except (DesignError, UsageError) as exc:
        print(f'ptstab {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        last = f' (last design phase started: {progress.phase})' if progress.phase else ''
        print(f'ptstab {args.command}: interrupted by Ctrl-C{last}', file=sys.stderr)
        return 130
    except ValueError as exc:   # RunLogError and other input problems name themselves
        print(f'ptstab {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
