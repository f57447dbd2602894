# SPDX-License-Identifier: Apache-2.0
"""Parameter files and dicts -> DesignSpec (shared by the nodes and the CLI)."""
from conftest import PAPER_EXAMPLE
import numpy as np
from ptstab_ros.core.params import (
    load_params_file,
    params_from_spec,
    parse_value,
    spec_from_params,
)
from ptstab_ros.core.system import DesignError
import pytest


def test_paper_example_file():
    p = load_params_file(str(PAPER_EXAMPLE))
    s = spec_from_params(p)
    assert np.array(s.A).shape == (4, 4) and np.array(s.B).shape == (4, 1)
    assert s.omega.D == 1.0 and s.eta == 5.0 and s.schedule == 'refined' and s.T is None
    assert p['x0'] == [0.5, -0.5, 0.5, -0.5]


def test_round_trip():
    s = spec_from_params(load_params_file(str(PAPER_EXAMPLE)))
    assert spec_from_params(params_from_spec(s.to_dict())).to_dict() == s.to_dict()


def test_node_section_overrides_wildcard(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(
        '/**:\n  ros__parameters:\n    eta: 1.0\ncontroller:\n  ros__parameters:\n    eta: 2.0\n'
    )
    assert load_params_file(str(f))['eta'] == 2.0
    assert load_params_file(str(f), node='plant')['eta'] == 1.0


@pytest.mark.parametrize('change,match', [
    ({'A': [0, 1, 0]}, 'A must have n\\*n = 16 entries for n = 4, got 3'),
    ({'B': [1, 0, 0]}, 'B must have n\\*m entries'),
    ({'omega': 'sphere'}, "unknown omega 'sphere'"),
    ({'T': -1.0}, 'T must be >= 0, got -1.0'),
    ({'u_max': 'big'}, 'u_max must be a number'),
    ({'gamma0': float('nan')}, 'gamma0 must be finite'),
    ({'omega': 'ellipsoid', 'omega_Q': [1, 0, 0, 1]}, 'omega_Q must be a 4x4 matrix'),
])
def test_bad_parameters_named(change, match):
    p = load_params_file(str(PAPER_EXAMPLE))
    p.update(change)
    with pytest.raises(DesignError, match=match):
        spec_from_params(p)


def test_parse_value():
    assert parse_value('1,-1,1,-1') == [1, -1, 1, -1]
    assert parse_value('[0, 1]') == [0, 1]
    assert parse_value('refined') == 'refined'
    assert parse_value('0.5') == 0.5
