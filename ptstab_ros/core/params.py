# SPDX-License-Identifier: Apache-2.0
"""ROS parameter files (ros__parameters) and parameter dicts -> a DesignSpec, for nodes and CLI."""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .design import DesignSpec
from .initial_sets import Ball, Ellipsoid, Omega, PointSet
from .system import as_matrix, DesignError
from ..param_schema import Parameter, ParameterError, read_yaml, schema

__all__ = ['DESIGN_PARAMETERS', 'CERTIFICATE_PARAMETERS', 'load_params_file',
           'spec_from_params', 'certified_from_params', 'x0_from_params', 'parse_value',
           'params_from_spec']

# The design's parameters: the plant model the controller shares with the plant node and the
# controller's design block of the nodes' schema (ptstab_ros/parameters.yaml, read without
# ROS). Their types, defaults and single-value checks are the schema's; the checks here are
# the design's own (shapes, what depends on other parameters).
DESIGN_PARAMETERS: Mapping[str, Parameter] = {**schema().block('plant_model'),
                                              **schema().block('design')}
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
    data = read_yaml(path, DesignError, 'parameter file ')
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


def _value(p: Mapping, name: str) -> Any:
    """Return parameter `name` of `p` checked by the schema, its default if absent."""
    param = DESIGN_PARAMETERS[name]
    if name not in p:
        if param.required:
            raise DesignError(f'{name} is required ({param.description})')
        return list(param.default) if param.is_array else param.default
    try:
        return param.check(p[name])
    except ParameterError as exc:
        raise DesignError(str(exc)) from None


def _matrices(p: Mapping) -> tuple[np.ndarray, np.ndarray, int]:
    A = np.array(_value(p, 'A'), dtype=float)
    n = _value(p, 'n')
    if n == 0:
        n = int(round(math.sqrt(A.size)))
        if n * n != A.size or n == 0:
            raise DesignError(f'A must have n*n entries (row-major), got {A.size}')
    if A.size != n * n:
        raise DesignError(f'A must have n*n = {n * n} entries for n = {n}, got {A.size}')
    A = as_matrix(A, 'A', (n, n))
    Bf = np.array(_value(p, 'B'), dtype=float)
    if Bf.size % n:
        raise DesignError(f'B must have n*m entries (row-major, n = {n}), got {Bf.size}')
    B = as_matrix(Bf, 'B', (n, Bf.size // n))
    return A, B, n


def spec_from_params(p: Mapping) -> DesignSpec:
    """Return the DesignSpec a parameter dict describes (errors name the parameter)."""
    A, B, n = _matrices(p)
    kind = _value(p, 'omega')
    omega: Omega
    if kind == 'ball':
        omega = Ball(_value(p, 'D'))
    elif kind == 'ellipsoid':
        omega = Ellipsoid(as_matrix(np.array(_value(p, 'omega_Q'), float), 'omega_Q', (n, n)))
    else:
        omega = PointSet(as_matrix(np.array(_value(p, 'omega_points'), float), 'omega_points',
                                   (None, n)))
    return DesignSpec(
        A=A,
        B=B,
        u_max=_value(p, 'u_max'),
        omega=omega,
        gamma0=_value(p, 'gamma0') or None,
        T=_value(p, 'T') or None,
        T_c=_value(p, 'T_c') or None,
        margin=_value(p, 'margin'),
        eta=_value(p, 'eta'),
        schedule=_value(p, 'schedule'),
        law=_value(p, 'law'),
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
    sample_time = _value(p, 'sample_time')
    epsilon = _value(p, 'epsilon')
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
         'T_c': float(spec.get('T_c') or 0.0)}
    for name in ('margin', 'eta', 'schedule', 'law'):
        p[name] = DESIGN_PARAMETERS[name].coerce(spec.get(name, DESIGN_PARAMETERS[name].default))
    if omega['kind'] == 'ball':
        p['D'] = float(omega['D'])
    elif omega['kind'] == 'ellipsoid':
        p['omega_Q'] = np.array(omega['Q'], float).ravel().tolist()
    else:
        p['omega_points'] = np.array(omega['points'], float).ravel().tolist()
    return p
