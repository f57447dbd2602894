# SPDX-License-Identifier: Apache-2.0
"""ROS parameter files (ros__parameters) and parameter dicts -> a DesignSpec, for nodes and CLI."""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .design import DesignSpec, SCHEDULES
from .initial_sets import Ball, Ellipsoid, Omega, PointSet
from .law_designs import LAWS
from .system import as_matrix, check_names, DesignError

__all__ = ['DESIGN_PARAMETERS', 'CERTIFICATE_PARAMETERS', 'load_params_file',
           'spec_from_params', 'certified_from_params', 'x0_from_params', 'parse_value',
           'params_from_spec']

# name: (type, default, description). One table for the controller node's declarations,
# the CLI and README's parameter reference.
DESIGN_PARAMETERS: dict[str, tuple[str, Any, str]] = {
    'A': ('double_array', [], 'state matrix, row-major n*n'),
    'B': ('double_array', [], 'input matrix, row-major n*m'),
    'n': ('integer', 0, 'state dimension (0: from len(A))'),
    'u_max': ('double', 1.0, 'input bound |u_i| <= u_max (> 0)'),
    'omega': ('string', 'ball', 'initial set: ball | ellipsoid | points'),
    'D': ('double', 1.0, 'radius of the initial ball (omega = ball), > 0'),
    'omega_Q': (
        'double_array',
        [],
        'ellipsoid {x^T Q x <= 1}: Q row-major n*n (omega = ellipsoid)',
    ),
    'omega_points': (
        'double_array',
        [],
        'points whose convex hull is the initial set, row-major k*n',
    ),
    'gamma0': ('double', 0.0, 'gamma(0); 0: the largest admissible (Omega inside E(gamma0))'),
    'T': ('double', 0.0, 'prescribed time; 0: smallest integer above the certified bound'),
    'T_c': ('double', 0.0, 'gain truncation time (Remark 2); 0: T - margin'),
    'margin': ('double', 0.2, 'T - T_c when T_c = 0 (paper: 0.2 s)'),
    'eta': ('double', 5.0, 'feedback factor: u = sat(-(1/2 + eta) B^T P x), eta >= 0'),
    'schedule': (
        'string',
        'refined',
        'gain schedule: refined (Remark 1) | reciprocal (Theorem 2)',
    ),
    'law': ('string', 'xie_zhou', 'control law: xie_zhou | zhou2020 | song2017'),
    'sample_time': (
        'double',
        0.0,
        'sample time dt in s the loop is certified for (zero-order '
        'hold; T_c chosen for it when T_c = 0); 0: continuous time',
    ),
    'epsilon': (
        'double',
        0.0,
        'target ||x(T)|| <= epsilon ||x(0)||, certified (T_c, and T '
        'when automatic, chosen for it); 0: none',
    ),
}
# Parameters of the certificate (ptstab_ros.core.certificate), not of the DesignSpec.
CERTIFICATE_PARAMETERS = ('sample_time', 'epsilon')


def parse_value(text: str) -> Any:
    """Return a command-line value: YAML scalars and lists, '1,-1,1,-1' as a list of floats."""
    import yaml
    if ',' in text and not text.strip().startswith('['):
        text = '[' + text + ']'
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise DesignError(f'cannot parse value {text!r}: {exc}') from exc


def load_params_file(path: str, node: str = 'controller') -> dict:
    """
    Parameters for `node` from a ROS 2 parameter YAML file.

    Sections '/**' (every node) and the node's own name (with or without a leading '/')
    are merged in that order, as rcl does for a node of that name.
    """
    import yaml
    try:
        with open(path, encoding='utf-8') as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise DesignError(f'cannot read parameter file {path}: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise DesignError(f'parameter file {path} is not valid YAML: {exc}') from exc
    if not isinstance(data, dict):
        raise DesignError(f'parameter file {path} must map node names to ros__parameters')
    out: dict = {}
    for key in ('/**', node, '/' + node):
        section = data.get(key)
        if isinstance(section, dict):
            params = section.get('ros__parameters')
            if not isinstance(params, dict):
                raise DesignError(f'parameter file {path}: section {key!r} has no ros__parameters')
            out.update(params)
    if not out:
        raise DesignError(f"parameter file {path} has no ros__parameters for '/**' or {node!r}")
    return out


def _float(p: Mapping, name: str) -> float:
    value = p.get(name, DESIGN_PARAMETERS[name][1])
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise DesignError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise DesignError(f'{name} must be finite, got {value}')
    return value


def _matrices(p: Mapping) -> tuple[np.ndarray, np.ndarray, int]:
    A = np.array(p.get('A', []), dtype=float).ravel()
    n = int(p.get('n', 0) or 0)
    if n == 0:
        n = int(round(math.sqrt(A.size)))
        if n * n != A.size or n == 0:
            raise DesignError(f'A must have n*n entries (row-major), got {A.size}')
    if A.size != n * n:
        raise DesignError(f'A must have n*n = {n * n} entries for n = {n}, got {A.size}')
    A = as_matrix(A, 'A', (n, n))
    Bf = np.array(p.get('B', []), dtype=float).ravel()
    if Bf.size == 0 or Bf.size % n:
        raise DesignError(f'B must have n*m entries (row-major, n = {n}), got {Bf.size}')
    B = as_matrix(Bf, 'B', (n, Bf.size // n))
    return A, B, n


def spec_from_params(p: Mapping) -> DesignSpec:
    """Return the DesignSpec a parameter dict describes (errors name the parameter)."""
    A, B, n = _matrices(p)
    kind = check_names(str(p.get('omega', 'ball')), ('ball', 'ellipsoid', 'points'), 'omega')
    omega: Omega
    if kind == 'ball':
        omega = Ball(_float(p, 'D'))
    elif kind == 'ellipsoid':
        omega = Ellipsoid(as_matrix(np.array(p.get('omega_Q', []), float), 'omega_Q', (n, n)))
    else:
        omega = PointSet(
            as_matrix(np.array(p.get('omega_points', []), float), 'omega_points', (None, n))
        )
    gamma0 = _float(p, 'gamma0')
    if gamma0 < 0:
        raise DesignError(f'gamma0 must be > 0 (or 0 for automatic), got {gamma0}')
    T = _float(p, 'T')
    if T < 0:
        raise DesignError(f'T must be > 0 (or 0 for automatic), got {T}')
    T_c = _float(p, 'T_c')
    if T_c < 0:
        raise DesignError(f'T_c must be > 0 (or 0 for T - margin), got {T_c}')
    u_max = _float(p, 'u_max')
    if u_max <= 0:
        raise DesignError(f'u_max must be > 0, got {u_max}')
    eta = _float(p, 'eta')
    if eta < 0:
        raise DesignError(f'eta must be >= 0, got {eta}')
    return DesignSpec(
        A=A,
        B=B,
        u_max=u_max,
        omega=omega,
        gamma0=gamma0 or None,
        T=T or None,
        T_c=T_c or None,
        margin=_float(p, 'margin'),
        eta=eta,
        schedule=check_names(str(p.get('schedule', 'refined')), SCHEDULES, 'schedule'),
        law=check_names(str(p.get('law', 'xie_zhou')), LAWS, 'law'),
    )


def certified_from_params(p: Mapping, choose_eta: bool = False):
    """
    (Design, Certificate) for a parameter dict.

    spec_from_params, then the certificate at the parameters' sample_time and epsilon
    (ptstab_ros.core.certificate.certified_design).

    choose_eta: eta is chosen (the largest certified up to the parameters' eta) instead of
    kept or refused.
    """
    from .certificate import certified_design
    spec = spec_from_params(p)
    sample_time = _float(p, 'sample_time')
    if sample_time < 0:
        raise DesignError(f'sample_time must be >= 0 s (0: continuous time), got {sample_time}')
    epsilon = _float(p, 'epsilon')
    if not 0 <= epsilon < 1:
        raise DesignError(f'epsilon must satisfy 0 < epsilon < 1 (or 0 for none), got {epsilon}')
    if spec.law != 'xie_zhou' and not (sample_time or epsilon):
        from .design import Design
        return Design(spec), None
    return certified_design(spec, sample_time, epsilon or None,
                            None if choose_eta else spec.eta)


def x0_from_params(p: Mapping, n: int) -> np.ndarray:
    x0 = np.array(p.get('x0', []), dtype=float).ravel()
    if x0.size != n:
        raise DesignError(f'x0 must have n = {n} entries, got {x0.size}')
    if not np.all(np.isfinite(x0)):
        raise DesignError(f'x0 has a non-finite entry: {x0.tolist()}')
    return x0


def params_from_spec(spec: Mapping) -> dict:
    """ROS parameters (flat, row-major) for a DesignSpec dict: the inverse of spec_from_params."""
    A = np.array(spec['A'], float)
    B = np.array(spec['B'], float)
    omega = spec['omega']
    p = {'A': A.ravel().tolist(), 'B': B.ravel().tolist(), 'n': int(A.shape[0]),
         'u_max': float(spec['u_max']), 'omega': omega['kind'],
         'gamma0': float(spec.get('gamma0') or 0.0), 'T': float(spec.get('T') or 0.0),
         'T_c': float(spec.get('T_c') or 0.0), 'margin': float(spec.get('margin', 0.2)),
         'eta': float(spec.get('eta', 5.0)), 'schedule': spec.get('schedule', 'refined'),
         'law': spec.get('law', 'xie_zhou')}
    if omega['kind'] == 'ball':
        p['D'] = float(omega['D'])
    elif omega['kind'] == 'ellipsoid':
        p['omega_Q'] = np.array(omega['Q'], float).ravel().tolist()
    else:
        p['omega_points'] = np.array(omega['points'], float).ravel().tolist()
    return p
