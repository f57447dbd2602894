# SPDX-License-Identifier: Apache-2.0
"""`ptstab check`: verify the paper's claims on a recorded run (input bound, convergence, law)."""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
from typing import Any
import warnings

import numpy as np
from numpy.typing import NDArray

from .core.system import DesignError
from .independent import IndependentLaw, NotRecomputable, NotSolved, select_samples
from .mcap_reader import TruncatedRunWarning
from .protocol import maneuver_time, NS_PER_S, STATUS
from .run_loader import load_run, LoadedRun, run_error, stamps_ns

__all__ = ['CONVERGENCE_TOL', 'RECOMPUTE_TOL', 'ENVELOPE_RTOL', 'RunCheck', 'analyze_run',
           'check_run', 'format_report']

# ||x(T)|| / ||x(0)|| below this counts as "x -> 0 at T". The paper's continuous-time
# claim is exact convergence; in double precision the offline continuous loop of the paper
# example reaches ~1e-20, a fine sampled loop (dt = 1 ms) ~1e-22, so 1e-6 separates
# "converged up to sampling and rounding" from "did not converge" with decades to spare.
CONVERGENCE_TOL = 1e-6
# A logged input against the law evaluated offline on the logged state: the controller runs
# the same code on the same doubles, so any difference beyond rounding means another law,
# another design or a state other than the one logged.
RECOMPUTE_TOL = 1e-9
# The recorded results the independent recompute reads (IndependentLaw).
INDEPENDENT_RESULTS = ('gamma0', 'T', 'T_c', 'delta_c', 'T_f')
# A recording whose first state of the maneuver is later than its start by more than this
# share of a sample time starts late (states of the maneuver's start are missing).
LATE_START_SAMPLES = 0.5
LATE_START_HINT = ('start the recorder before the plant (a lockstep plant waits for every '
                   "subscription of 'state' it sees) or give the plant min_subscribers:=2")
# V(t_k) against the certified envelope, and x(0) against Omega and E(gamma0): relative slack
# for the rounding of V and of the level (both are computed from the same doubles).
ENVELOPE_RTOL = 1e-9


@dataclass
class RunCheck:
    """The claims on one run; ``holds`` is None for a claim the run does not reach."""

    report: dict[str, Any] = field(default_factory=dict)

    @property
    def all_hold(self) -> bool:
        return bool(self.report['all_hold'])


def _recompute(run: LoadedRun) -> tuple[dict[str, Any], dict[str, Any], NDArray, list]:
    """
    Input bound and recomputation of every logged input; u aligned to the unique states.

    Each input is recomputed with the design record that governs its stamp. The last item
    lists the recomputed inputs of the law (t, record, state index, logged u) for the
    independent recompute.
    """
    index = {int(s): k for k, s in enumerate(run.state_ns)}
    first_u: dict[int, NDArray] = {}
    u_on_states = np.full((len(run.state_ns), run.m), np.nan)
    worst = (0.0, None)
    max_abs, u_max_at, bound_ok = 0.0, run.last.design.system.u_max, True
    counts = {'recomputed': 0, 'reanswered': 0, 'zero_commands': 0, 'unpaired_nonzero': 0,
              'ungoverned_nonzero': 0}
    zero = np.zeros(run.m)
    recomputed = []
    for k in range(len(run.input_ns)):
        u = run.u[k]
        stamp = int(run.input_ns[k])
        rec = run.record_for(stamp)
        peak = float(np.max(np.abs(u)))
        u_max = (rec or run.last).design.system.u_max
        if peak > max_abs:
            max_abs, u_max_at = peak, u_max
        bound_ok &= peak <= u_max
        j = index.get(stamp)
        if stamp in first_u and np.array_equal(u, first_u[stamp]):
            counts['reanswered'] += 1       # the answer to a re-sent state
            continue
        if stamp in first_u or j is None or rec is None:
            if not np.any(u):
                counts['zero_commands'] += 1  # stale/stopped controller: u = 0 by design
                continue
            if j is None:
                counts['unpaired_nonzero'] += 1
                continue
            if rec is None:
                counts['ungoverned_nonzero'] += 1   # before the first record's stamp
                continue
        t = maneuver_time(stamp, rec.start_ns)
        u_law = zero if rec.record.zero_input else rec.law(t, run.x[j])[0]
        dev = float(np.max(np.abs(u - u_law)))
        counts['recomputed'] += 1
        if stamp not in first_u:
            first_u[stamp] = u
            u_on_states[j] = u
            if not rec.record.zero_input:
                recomputed.append((t, rec, j, u))
        if dev > worst[0] or worst[1] is None:
            worst = (dev, t)
    bound = {'max_abs_u': max_abs, 'u_max': u_max_at, 'holds': bool(bound_ok)}
    max_dev = worst[0] if counts['recomputed'] else None
    holds = (counts['recomputed'] > 0 and max_dev <= RECOMPUTE_TOL
             and counts['unpaired_nonzero'] == 0 and counts['ungoverned_nonzero'] == 0)
    recompute = {'max_deviation': max_dev, 'at_t': worst[1], 'tolerance': RECOMPUTE_TOL,
                 **counts, 'holds': bool(holds)}
    return bound, recompute, u_on_states, recomputed


def _independent(run: LoadedRun, recomputed: list) -> dict[str, Any]:
    """
    Compare a subsample of the inputs with ptstab_ros.independent (no code shared).

    Per governing record: every input of the first second, those within a second of T_c and
    an even spread of the rest (independent.select_samples). Each input against the law
    recomputed from the record's spec and results: |u_logged - u| <= its own tolerance
    (IndependentLaw.tolerance, which grows with cond(P) in the scaled frame). An input whose
    P(gamma) the recompute cannot solve (independent.NotSolved: a plant in general
    coordinates at a large gamma), or every input of a record whose refined schedule needs
    such a P, is not compared and counted in 'not_compared': no verdict on it either way.
    """
    out: dict[str, Any] = {'count': 0, 'max_deviation': None, 'tolerance': None,
                           'max_ratio': None, 'at_t': None, 'holds': None}
    if not recomputed:
        out['reason'] = 'no input of the law to recompute'
        return out
    gamma_status = _status_gamma(run)
    laws: dict[str, Any] = {}
    worst = (-1.0, 0.0, 0.0, 0.0)     # ratio, deviation, tolerance, t
    worst_gamma, max_cond, T_f_dev, closure = 0.0, 0.0, 0.0, 0.0
    groups: dict[int, list] = {}
    for item in recomputed:
        groups.setdefault(id(item[1]), []).append(item)
    unsolved = 0
    lowest: NotSolved | None = None   # of the refusals, the one at the smallest gamma

    def not_compared(exc: NotSolved, count: int) -> None:
        nonlocal unsolved, lowest
        unsolved += count
        if lowest is None or exc.gamma < lowest.gamma:
            lowest = exc
    try:
        for items in groups.values():
            rec = items[0][1]
            key = json.dumps([{k: v for k, v in rec.record.spec.items() if k != 'eta'},
                              {k: rec.record.results.get(k) for k in INDEPENDENT_RESULTS}],
                             sort_keys=True)
            ts = np.array([item[0] for item in items])
            if key not in laws:
                try:
                    laws[key] = IndependentLaw(rec.record.spec, rec.record.results, rec.eta)
                except NotSolved as exc:   # the refined schedule (or gamma_c) needs it
                    laws[key] = exc
            if isinstance(laws[key], NotSolved):
                T_c = float(rec.record.results['T_c'])   # IndependentLaw read it
                not_compared(laws[key], len(select_samples(ts, T_c)))
                continue
            law = laws[key].at_eta(rec.eta)
            for i in select_samples(ts, law.T_c):
                t, _, j, u = items[i]
                try:
                    u_ind, tol, gamma = law(t, run.x[j])
                except NotSolved as exc:
                    not_compared(exc, 1)
                    continue
                dev = float(np.max(np.abs(u - u_ind)))
                ratio = dev / tol if tol > 0 else (0.0 if dev == 0 else math.inf)
                if ratio > worst[0]:
                    worst = (ratio, dev, tol, t)
                out['count'] += 1
                out['max_deviation'] = max(out['max_deviation'] or 0.0, dev)
                recorded = gamma_status.get(int(run.state_ns[j]))
                if recorded is not None:
                    worst_gamma = max(worst_gamma, abs(recorded - gamma) / gamma)
                max_cond = max(max_cond, law.gain(gamma)[2])
            if law.T_f is not None and law.T_f_recorded is not None:
                T_f_dev = max(T_f_dev, abs(law.T_f - float(law.T_f_recorded)) / law.T_f)
                closure = max(closure, law.closure)
    except NotRecomputable as exc:
        return {**out, 'count': 0, 'max_deviation': None, 'reason': str(exc)}
    except ValueError as exc:
        raise run_error(run.log, f'independent recompute: {exc}') from None
    except (np.linalg.LinAlgError, ArithmeticError) as exc:
        return {**out, 'holds': False,
                'reason': f'the independent solve failed ({exc}): the law is not verified'}
    out['not_compared'] = unsolved
    if lowest is not None:
        out['not_compared_from_gamma'] = lowest.gamma
        out['not_compared_reason'] = str(lowest)
    if not out['count']:
        why = out.get('not_compared_reason', 'no input was selected')
        return {**out, 'reason': f'not verified: {why}'}
    out.update(tolerance=worst[2], max_ratio=worst[0], at_t=worst[3],
               max_cond_P=max_cond, gamma_bar_status_rel_deviation=worst_gamma,
               T_f_rel_deviation=T_f_dev, schedule_closure=closure,
               holds=bool(worst[0] <= 1.0))
    return out


def _status_gamma(run: LoadedRun) -> dict[int, float]:
    """gamma_bar of the status messages by stamp (empty for a run without status)."""
    try:
        status = run.log.status
        stamps = stamps_ns(run.log.raw[run.log.topic(STATUS)])
        column = status.column('gamma_bar')
    except KeyError:
        return {}
    return {int(s): float(g) for s, g in zip(stamps, column)}


def _convergence(run: LoadedRun, tolerance: float = CONVERGENCE_TOL
                 ) -> tuple[dict[str, Any], NDArray]:
    """||x|| at T_c and T relative to ||x(0)|| of the last maneuver; x != 0 before T."""
    rec = run.last
    design = rec.design
    t = (run.state_ns - rec.start_ns) / NS_PER_S
    norms = np.linalg.norm(run.x, axis=1)
    in_maneuver = np.nonzero(t >= 0)[0]
    if in_maneuver.size == 0:
        raise run_error(run.log, f'no state at or after the maneuver start '
                        f'{rec.start_ns / NS_PER_S:g} s')
    k0 = in_maneuver[np.argmin(t[in_maneuver])]
    x0 = float(norms[k0])
    if x0 == 0.0:
        raise run_error(run.log, 'x(0) = 0 at the maneuver start: nothing to stabilize')
    dt = float(np.median(np.diff(t[in_maneuver]))) if in_maneuver.size > 1 else 0.0
    t_last = float(t[in_maneuver].max())

    def at(time: float) -> float | None:
        if t_last < time - 0.5 * dt:
            return None  # the run ends before `time`
        k = in_maneuver[np.argmin(np.abs(t[in_maneuver] - time))]
        return float(norms[k] / x0)

    before = in_maneuver[t[in_maneuver] < design.T]
    nonzero = bool(np.all(norms[before] > 0.0))
    x_T = at(design.T)
    if not nonzero:
        holds: bool | None = False
    elif x_T is None:
        holds = None
    else:
        holds = x_T <= tolerance
    conv = {'x0_norm': x0, 'x_Tc_rel': at(design.T_c), 'x_T_rel': x_T,
            'min_rel_before_T': float(norms[before].min() / x0) if before.size else None,
            'nonzero_before_T': nonzero, 'reached_T': x_T is not None,
            't0': float(t[k0]), 't_last': t_last, 'tolerance': tolerance,
            'holds': holds}
    return conv, t


def analyze_run(path: str | Path) -> tuple[RunCheck, LoadedRun, NDArray, NDArray]:
    """All claims on a run: (RunCheck, LoadedRun, maneuver times of the states, u on them)."""
    run = load_run(path)
    bound, recompute, u_states, recomputed = _recompute(run)
    independent = _independent(run, recomputed)
    cert = _certificate(run)
    conv, t = _convergence(run, CONVERGENCE_TOL if cert is None else cert.epsilon_certified)
    d = run.last.design
    certified = _certificate_claims(run, cert, t)
    claims = [bound['holds'], conv['holds'], recompute['holds'], independent['holds']] + [
        c['holds'] for c in certified.values() if isinstance(c, dict) and 'holds' in c]
    counts = run.log.counts()
    status = [c for topic, c in counts.items() if topic.rsplit('/', 1)[-1] == 'status']
    report = {
        'file': str(run.log.path), 'truncated': run.log.truncated, 'warning': run.log.warning,
        'design': {'n': d.n, 'm': d.m, 'gamma0': d.gamma0, 'T': d.T, 'T_c': d.T_c,
                   'gamma_c': d.gamma_c, 'law': d.law, 'eta': run.last.eta,
                   'maneuver_start': run.last.start_ns / NS_PER_S,
                   'records': len(run.records)},
        'samples': {'states': len(run.state_ns), 'states_repeated': run.state_repeated,
                    'inputs': len(run.input_ns), 'status': status[0] if status else 0},
        'input_bound': bound, 'convergence': conv, 'recompute': recompute,
        'independent_recompute': independent,
        **certified,
        'all_hold': all(c is not False for c in claims),
    }
    late = _late_start(conv, t)
    if late is not None:
        report['late_start'] = late
    return RunCheck(report), run, t, u_states


def _late_start(conv: dict[str, Any], t: NDArray) -> dict[str, Any] | None:
    """
    Return how much of the maneuver's start the recording misses, or None.

    The first recorded state of the maneuver is at maneuver time ``t0`` > 0 (a recorder matched
    after the maneuver's first state, or a resumed maneuver recorded from its resumption):
    the claims on x(0) are then made on that state, not on the maneuver's x(0).
    """
    keep = t[t >= 0]
    dt = float(np.median(np.diff(np.sort(keep)))) if keep.size > 1 else 0.0
    t0 = conv['t0']
    if dt <= 0 or t0 <= LATE_START_SAMPLES * dt:
        return None
    return {'missing_s': t0, 'missing_states': int(round(t0 / dt)), 'dt': dt,
            'hint': LATE_START_HINT}


def late_start_line(late: dict[str, Any]) -> str:
    """Return the one line that says a recording starts after the maneuver's first state."""
    return (f"late start: the recording starts {late['missing_s']:.6g} s after the maneuver "
            f"start: about {late['missing_states']} states (dt = {late['dt']:g} s) are missing "
            f"and x(0) is the first recorded state; to avoid it, {late['hint']}")


def _certificate(run: LoadedRun):
    """
    Return the certificate of the last design record, recomputed from its design.

    (None: no certificate recorded, or a law without one).
    """
    from .core.certificate import certify
    rec = run.last
    recorded = rec.record.certificate
    if not isinstance(recorded, dict) or rec.design.law != 'xie_zhou':
        return None
    try:
        return certify(rec.design, float(recorded.get('sample_time') or 0.0),
                       recorded.get('epsilon'), with_eta_max=False, eta=rec.eta)
    except DesignError as exc:
        raise run_error(run.log, f'the recorded design is not certified at its sample time: '
                        f'{exc}') from None


def _certificate_claims(run: LoadedRun, cert, t: NDArray) -> dict[str, Any]:
    """x(0) in Omega and in E(gamma0); V(t_k) under the certified envelope; the sample rate."""
    from .core.certificate import frame_V
    from .core.laws import StatusEvaluator
    rec = run.last
    design = rec.design
    keep = np.nonzero(t >= 0)[0]
    k0 = keep[np.argmin(t[keep])]
    x0 = run.x[k0]
    omega = design.spec.omega
    level = float(omega.level(np.outer(x0, x0)) if omega.kind != 'points' else 0.0)
    inside = _in_omega(omega, x0)
    status = StatusEvaluator(design)
    V0 = status(0.0, x0)[1]
    limit = design.method.level_limit
    out: dict[str, Any] = {'initial_set': {
        'omega': omega.kind, 'x0': x0.tolist(), 'omega_measure': level,
        'in_omega': inside, 'V0': V0, 'E_level': limit,
        'in_E_gamma0': bool(V0 <= limit * (1 + ENVELOPE_RTOL)),
        'holds': bool(inside and V0 <= limit * (1 + ENVELOPE_RTOL))}}
    if cert is None:
        return out
    tk = t[keep]
    # V in P's frame (V = 2 n gamma^2 |L^T D M x|^2): the system-coordinate P of the status
    # tables has cond(P) up to 1e28 on plants in ordinary coordinates (docs/certificate.md).
    V = frame_V(design, tk, run.x[keep])
    V0 = float(V[np.argmin(tk)])
    out['initial_set']['V0'] = V0
    out['initial_set']['in_E_gamma0'] = bool(V0 <= limit * (1 + ENVELOPE_RTOL))
    out['initial_set']['holds'] = bool(inside and V0 <= limit * (1 + ENVELOPE_RTOL))
    bound = cert.V_bound(tk, V0)
    ratio = np.where(bound > 0, V / np.where(bound > 0, bound, 1.0), np.where(V > 0, np.inf, 0.0))
    ratio[np.argmin(tk)] = 0.0 if tk.size > 1 else ratio[0]   # V(0)/V(0): not informative
    worst = int(np.argmax(ratio))
    out['certificate'] = {**cert.to_dict(), 'recorded': rec.record.certificate}
    below = bool(ratio[worst] <= 1.0 + ENVELOPE_RTOL)
    # A continuous-time envelope says nothing about a sampled loop (every recording is one):
    # it is reported, and claimed only by a certificate for the run's sample time.
    out['envelope'] = {'max_ratio': float(ratio[worst]), 'at_t': float(tk[worst]),
                       'samples': int(tk.size), 'tolerance': ENVELOPE_RTOL,
                       'at': 'samples' if cert.sample_time > 0 else 'continuous',
                       'claimed': cert.sample_time > 0, 'below': below}
    if cert.sample_time > 0:
        out['envelope']['holds'] = below
    if cert.sample_time > 0:
        gaps = np.diff(run.state_ns[keep]) / NS_PER_S
        top = float(gaps.max()) if gaps.size else 0.0
        # Information, not a claim: a realtime loop's jitter leaves the certificate's
        # uniform sampling; the envelope claim above says whether V stayed under it.
        out['sample_rate'] = {'sample_time': cert.sample_time, 'max_interval': top,
                              'intervals_above': int(np.count_nonzero(
                                  gaps > cert.sample_time * (1 + 1e-3))),
                              'uniform': bool(top <= cert.sample_time * (1 + 1e-3))}
    return out


def _in_omega(omega, x0: NDArray) -> bool:
    """x0 in the recorded initial set (ball, ellipsoid, convex hull of points)."""
    if omega.kind == 'ball':
        return bool(np.linalg.norm(x0) <= omega.D * (1 + ENVELOPE_RTOL))
    if omega.kind == 'ellipsoid':
        return bool(x0 @ omega.Q @ x0 <= 1 + ENVELOPE_RTOL)
    from scipy.optimize import linprog
    pts = omega.points
    A_eq = np.vstack([pts.T, np.ones((1, len(pts)))])
    b_eq = np.append(x0, 1.0)
    res = linprog(np.zeros(len(pts)), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method='highs')
    return bool(res.status == 0)


def _fmt(value: float | None) -> str:
    return '-' if value is None else f'{value:.3g}'


def _verdict(holds: bool | None) -> str:
    return {True: 'yes', False: 'NO', None: 'not reached'}[holds]


def format_report(report: dict[str, Any]) -> str:
    """Return the claim | value | holds table of `ptstab check`."""
    d, s = report['design'], report['samples']
    b, c, r = report['input_bound'], report['convergence'], report['recompute']
    rows = [
        ('|u_i| <= u_max at every input', f"max |u| = {_fmt(b['max_abs_u'])}, "
         f"u_max = {_fmt(b['u_max'])}", _verdict(b['holds'])),
        ('x(t) != 0 for 0 <= t < T', f"min ||x||/||x0|| = {_fmt(c['min_rel_before_T'])}",
         _verdict(c['nonzero_before_T'])),
        (f"||x(T_c)||/||x0|| (T_c = {d['T_c']:g} s)", _fmt(c['x_Tc_rel']),
         '' if c['x_Tc_rel'] is not None else 'not reached'),
        (f"||x(T)||/||x0|| <= {c['tolerance']:.3g} (T = {d['T']:g} s, "
         + ('certified' + (f", dt = {report['certificate']['sample_time']:g} s"
                           if report['certificate']['sample_time'] else ', continuous time')
            if 'certificate' in report else 'no certificate recorded') + ')',
         ('observed ' + _fmt(c['x_T_rel'])) if c['reached_T']
         else f"run ends at t = {c['t_last']:g} s",
         _verdict(c['holds'])),
        (f'u = law(t, x), |du| <= {RECOMPUTE_TOL:g}',
         f"max |du| = {_fmt(r['max_deviation'])} ({r['recomputed']} inputs)",
         _verdict(r['holds'])),
    ]
    ind = report.get('independent_recompute')
    if ind is not None:
        if ind['count']:
            value = (f"max |du| = {_fmt(ind['max_deviation'])} ({ind['count']} inputs), "
                     f"max |du|/tol = {_fmt(ind['max_ratio'])}")
            if ind.get('not_compared'):
                value += (f"; {ind['not_compared']} not compared (P(gamma) not solvable in "
                          f"double precision from gamma = {ind['not_compared_from_gamma']:.4g})")
        else:
            value = ind.get('reason', '-')
        rows.append(('u = independent P(gamma_bar(t)) (scipy), |du| <= tol(cond P)', value,
                     _verdict(ind['holds']) if ind['count'] or ind['holds'] is False
                     else 'not computed'))
    if 'initial_set' in report:
        i = report['initial_set']
        rows.append((f"x(0) in Omega ({i['omega']}) and in E(gamma0)",
                     f"V(0) = {i['V0']:.6g} <= {i['E_level']:g}", _verdict(i['holds'])))
    if 'envelope' in report:
        e = report['envelope']
        rows.append(('V(t_k) <= certified envelope at the samples (not between)'
                     + ('' if e['claimed'] else ' (continuous-time certificate)'),
                     f"max V/bound = {e['max_ratio']:.3g} ({e['samples']} samples)",
                     _verdict(e['holds']) if e['claimed'] else '(information)'))
    if 'sample_rate' in report:
        q = report['sample_rate']
        rows.append((f"state intervals <= certified dt = {q['sample_time']:g} s",
                     f"max interval = {q['max_interval']:.6g} s, {q['intervals_above']} above",
                     '' if q['uniform'] else '(information)'))
    w0 = max(len(row[0]) for row in rows)
    w1 = max(len(row[1]) for row in rows)
    lines = [f"file: {report['file']}" + (' (truncated)' if report['truncated'] else ''),
             f"design: n={d['n']} m={d['m']} law={d['law']} gamma0={d['gamma0']:.6g} "
             f"T={d['T']:g} T_c={d['T_c']:g} gamma_c={d['gamma_c']:.6g} eta={d['eta']:g} "
             f"({d['records']} record(s), maneuver start {d['maneuver_start']:g} s)",
             f"samples: {s['states']} states ({s['states_repeated']} re-sent), "
             f"{s['inputs']} inputs ({r['reanswered']} re-answers, {r['zero_commands']} "
             f"u = 0 commands, {r['unpaired_nonzero']} without a state), {s['status']} status",
             *([late_start_line(report['late_start'])] if 'late_start' in report else []),
             '',
             f"{'claim':<{w0}} | {'value':<{w1}} | holds",
             f"{'-' * w0}-+-{'-' * w1}-+------"]
    lines += [f'{a:<{w0}} | {v:<{w1}} | {h}' for a, v, h in rows]
    lines.append(f"all claims hold: {'yes' if report['all_hold'] else 'NO'}")
    return '\n'.join(lines)


def plot_checked_run(path: str, run: LoadedRun, t: NDArray, u: NDArray) -> None:
    """||x||, u (and U from the status topic) and gamma_bar over the maneuver time."""
    from .plots import plot_run
    design = run.last.design
    keep = t >= 0
    gamma = np.array([design.gamma_bar(v) for v in t[keep]])
    U = None
    try:
        status = run.log.status
        U_cols = [f'U{i + 1}' for i in range(run.m)]
        if all(c in status.names for c in U_cols):
            status_ns = stamps_ns(run.log.raw[run.log.topic(STATUS)])
            idx = {int(s): k for k, s in enumerate(status_ns)}
            U = np.full((len(t), run.m), np.nan)
            for j, stamp in enumerate(run.state_ns):
                k = idx.get(int(stamp))
                if k is not None:
                    U[j] = [status.column(c)[k] for c in U_cols]
            U = U[keep]
    except KeyError:
        pass  # a run without status: no unsaturated command to draw
    plot_run(path, t[keep], run.x[keep], u[keep], t[keep], gamma, T=design.T,
             T_c=design.T_c, U=U, u_max=design.system.u_max,
             title=f'{Path(run.log.path).name}: n={design.n} m={design.m} T={design.T:g} s')


def check_run(path: str | Path, as_json: bool = False, plot: str | None = None) -> int:
    """
    Verify the paper's claims on a recorded run and print the result.

    Parameters
    ----------
    path : str or Path
        Run file (MCAP) of the recorder.
    as_json : bool
        Print one JSON object instead of the table.
    plot : str, optional
        Write a figure of ||x||, u and gamma_bar over the maneuver time to this file.

    Returns
    -------
    int
        0 when every claim the run reaches holds, 1 when one fails.

    Raises
    ------
    ValueError
        Unusable input: not an MCAP run, no design record, a record without a usable
        'spec', samples of another system (the message names the mismatch).

    Notes
    -----
    Claims (Xie & Zhou, Theorem 2 with the truncation of Remark 2):

    - input bound: |u_i| <= u_max at every logged input, compared exactly (the saturation
      clips to u_max exactly);
    - convergence: x(t) != 0 for every state with 0 <= t < T, and
      ||x(T)|| / ||x(0)|| <= CONVERGENCE_TOL (1e-6) at the state nearest T, t the maneuver
      time (stamp - maneuver start of the record in force at the end). A run ending before T does
      not reach the claim ("not reached", JSON null), which does not fail the check;
      ||x(T_c)|| / ||x(0)|| is reported for information;
    - recomputation: every logged input against the law rebuilt from the design record
      that governs its stamp (the one with the latest ``effective_from_ns`` at or before
      it, at that record's eta and maneuver start; u = 0 for a record of a stopped or
      inactive controller), evaluated on the logged state of the same stamp:
      max |u_logged - u_law| <= RECOMPUTE_TOL (1e-9). A repeated input equal to the first
      for its stamp (answer to a re-sent state) and an input u = 0 repeating a stamp or
      without a state (the controller's stale command) are counted, not recomputed; a
      nonzero input without a state of its stamp, or stamped before every record, fails
      the claim.

    A truncated file (recorder killed) is checked on what it holds; its warning goes to
    stderr as one line. A recording whose first state of the maneuver is later than the
    maneuver start (by more than LATE_START_SAMPLES sample times) gets a ``late_start`` entry
    (seconds and states missing, the sample time, how to avoid it) and one line in the table.

    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', TruncatedRunWarning)
        result, run, t, u = analyze_run(path)
    report = result.report
    if report['truncated']:
        print(f"ptstab check: warning: {' '.join(report['warning'].split())}", file=sys.stderr)
    if plot:
        plot_checked_run(plot, run, t, u)
    if as_json:
        print(json.dumps(report, sort_keys=False))
    else:
        print(format_report(report))
    return 0 if result.all_hold else 1
