# SPDX-License-Identifier: Apache-2.0
"""The nodes' parameter schema (ptstab_ros/parameters.yaml) and its loader, in-process."""
from importlib import resources
import math

from ptstab_ros.core.design import DesignSpec, SCHEDULES
from ptstab_ros.core.law_designs import LAWS
from ptstab_ros.core.params import DESIGN_PARAMETERS
from ptstab_ros.param_schema import (
    NODES,
    Parameter,
    ParameterError,
    parse,
    schema,
    SchemaError,
    Validator,
    VALIDATORS,
)
from ptstab_ros.protocol import TOPIC_TYPES
import pytest
import yaml


def made_up(text: str):
    """Return the Schema of a YAML text (the three node sections added if absent)."""
    data = yaml.safe_load(text)
    for node in NODES:
        data.setdefault(node, {})
    return parse(data, 'made_up.yaml')


def entry(kind: str, validation: dict) -> Parameter:
    text = yaml.safe_dump({'plant': {'p': {'type': kind, 'description': 'a parameter',
                                           'validation': validation}}})
    return made_up(text).node('plant')['p']


# validator, arguments, type, values accepted, values refused, the refusal of the first
VALIDATOR_CASES = [
    ('bounds<>', [0.0, 1.0], 'double', [0.0, 0.5, 1.0], [-0.1, 1.5],
     r'^p must be within \[0, 1\], got -0\.1$'),
    ('gt<>', [0.0], 'double', [1e-300, 2.0], [0.0, -1.0], r'^p must be > 0, got 0\.0$'),
    ('gt_eq<>', [0.0], 'double', [0.0, 3.0], [-1e-9], r'^p must be >= 0, got -1e-09$'),
    ('lt<>', [1.0], 'double', [0.999, -5.0], [1.0, 2.0], r'^p must be < 1, got 1\.0$'),
    ('lt_eq<>', [3], 'int', [3, -2], [4], r'^p must be <= 3, got 4$'),
    ('one_of<>', [['a', 'b']], 'string', ['a', 'b'], ['c', 'A'],
     r"^unknown p 'c'; expected one of: a, b$"),
    ('not_empty<>', [], 'double_array', [[1.0]], [[]], r'^p must not be empty$'),
    ('not_empty<>', None, 'string', ['x'], [''], r'^p must not be empty$'),
    ('size_gt<>', [1], 'string_array', [['a', 'b']], [['a']], r'^p must have more than 1 '
     r'entries, got 1$'),
    ('size_lt<>', 2, 'string_array', [['a']], [['a', 'b']], r'^p must have fewer than 2 '
     r'entries, got 2$'),
    ('fixed_size<>', [3], 'double_array', [[1.0, 2.0, 3.0]], [[1.0], [1.0] * 4],
     r'^p must have 3 entries, got 1$'),
    ('ptstab_ros::sentinel_or_gt_eq', [-1.0, 0.0], 'double', [-1.0, 0.0, 7.5], [-0.5, -2.0],
     r'^p must be -1 or >= 0, got -0\.5$'),
]


def test_every_validator_has_a_case():
    assert {case[0] for case in VALIDATOR_CASES} == set(VALIDATORS)


@pytest.mark.parametrize('name, args, kind, good, bad, message', VALIDATOR_CASES,
                         ids=[f'{c[0]}-{c[2]}' for c in VALIDATOR_CASES])
def test_validator_accepts_and_refuses(name, args, kind, good, bad, message):
    param = entry(kind, {name: args})
    for value in good:
        assert param.check(value) == value
    for value in bad:
        with pytest.raises(ParameterError):
            param.check(value)
    with pytest.raises(ParameterError, match=message):
        param.check(bad[0])


def test_validators_combine_and_give_the_range():
    epsilon = schema().node('controller')['epsilon']
    assert epsilon.bounds() == (0.0, 1.0)
    assert epsilon.expects() == '>= 0, < 1'
    assert epsilon.check(0.0) == 0.0
    with pytest.raises(ParameterError, match=r'^epsilon must be < 1, got 1\.0$'):
        epsilon.check(1.0)
    assert schema().node('controller')['u_max'].bounds() == (0.0, math.inf)
    assert schema().node('plant')['n'].bounds() == (0, 10000)
    assert schema().node('controller')['omega'].bounds() is None


@pytest.mark.parametrize('kind, value, message', [
    ('double', math.nan, r'^p must be finite, got nan$'),
    ('double', math.inf, r'^p must be finite, got inf$'),
    ('double', 'big', r"^p must be a number, got 'big'$"),
    ('double', True, r'^p must be a number, got True$'),
    ('int', 2.5, r'^p must be an integer, got 2\.5$'),
    ('string', 3, r'^p must be a string, got 3$'),
    ('bool', 1, r'^p must be true or false, got 1$'),
    ('double_array', [0.0, math.nan], r'^p has a non-finite entry nan \(index 1\)$'),
    ('double_array', [0.0, 'x'], r"^p must be a list of double values, got the entry 'x'"),
    ('double_array', 1.0, r'^p must be a list of double values, got 1\.0$'),
    ('string_array', 'abc', r"^p must be a list of string values, got 'abc'$"),
])
def test_types_are_checked_by_name(kind, value, message):
    with pytest.raises(ParameterError, match=message):
        entry(kind, {}).check(value)


def test_values_are_coerced_as_ros_would_type_them():
    assert entry('double', {}).check(2) == 2.0 and isinstance(entry('double', {}).check(2), float)
    assert entry('int', {}).check(4.0) == 4
    # nested lists (the CLI's --A '[[0, 1], [0, 0]]') are read row-major
    assert entry('double_array', {}).check([[0, 1], [2, 3]]) == [0.0, 1.0, 2.0, 3.0]


@pytest.mark.parametrize('text, message', [
    ('plant: {p: {type: float, description: d}}',
     r"made_up.yaml: plant.p: type 'float' is not one of: bool, int, double"),
    ('plant: {p: {description: d}}', r'plant.p: an entry needs a type'),
    ('plant: {p: {q: {type: int, description: d}}}', r'plant.p: an entry needs a type'),
    ('plant: {p: {type: int}}', r'plant.p: needs a description'),
    ('plant: {p: {type: int, description: d, default: 1}}',
     r'plant.p: unknown field\(s\) default; fields: type, default_value'),
    ('plant: {p: {type: int, description: d, read_only: yes please}}',
     r"plant.p: read_only must be true or false, got 'yes please'"),
    ('plant: {p: {type: int, description: d, validation: {between<>: [0, 1]}}}',
     r"plant.p.validation: unknown validator 'between<>'"),
    ('plant: {p: {type: int, description: d, validation: {bounds<>: [0]}}}',
     r'plant.p.validation: bounds<> takes 2 argument\(s\), got \[0\]'),
    ('plant: {p: {type: string, description: d, validation: {gt<>: [0]}}}',
     r'plant.p.validation: gt<> does not apply to type string'),
    ('plant: {p: {type: string, description: d, validation: {one_of<>: [a]}}}',
     r"plant.p.validation: one_of<> takes a list of values, got 'a'"),
    ('plant: {p: {type: double, description: d, default_value: 0.0, validation: {gt<>: [0]}}}',
     r'plant.p: default_value 0.0 refused: p must be > 0, got 0.0'),
    ('plant: {p: {type: double, description: d, default_value: fast}}',
     r"plant.p: default_value 'fast' refused: p must be a number"),
    ('unused: {p: {type: int, description: d}}',
     r'made_up.yaml: block unused is merged into no node'),
])
def test_a_bad_schema_entry_is_an_error_naming_it(text, message):
    with pytest.raises(SchemaError, match=message):
        made_up(text)


def test_a_missing_node_section_is_an_error():
    with pytest.raises(SchemaError, match=r'no section for node\(s\) recorder'):
        parse(yaml.safe_load('controller: {}\nplant: {}\n'), 'made_up.yaml')


def test_a_block_merged_into_two_nodes_is_one_entry():
    source = made_up('shared: &shared\n  k: {type: int, default_value: 1, description: d}\n'
                     'controller: {<<: *shared}\nplant: {<<: *shared}\n')
    assert source.node('controller')['k'] is source.node('plant')['k'] \
        is source.block('shared')['k']
    assert 'k' not in source.node('recorder')


def test_plant_and_controller_read_the_one_plant_model_entry():
    plant, controller = schema().node('plant'), schema().node('controller')
    shared = schema().block('plant_model')
    assert set(shared) == {'A', 'B', 'n', 'u_max'}
    for name, param in shared.items():
        assert plant[name] is param and controller[name] is param, name
        assert DESIGN_PARAMETERS[name] is param
    # the node modules declare these very sections
    from plant_sim.plant_node import PARAMETERS as PLANT
    from ptstab_ros.controller_node import PARAMETERS as CONTROLLER
    assert PLANT is plant and CONTROLLER is controller
    from ptstab_ros.node_parameters import descriptor
    assert descriptor(plant['u_max']) == descriptor(controller['u_max'])


def test_the_schema_file_is_package_data():
    text = resources.files('ptstab_ros').joinpath('parameters.yaml').read_text()
    assert parse(yaml.safe_load(text)).nodes.keys() == schema().nodes.keys()


def test_the_schema_agrees_with_the_code_it_describes():
    design = {**schema().block('plant_model'), **schema().block('design')}

    def one_of(param):
        (validator,) = [v for v in param.validators if v.name == 'one_of<>']
        return tuple(validator.args[0])
    assert one_of(design['law']) == LAWS
    assert one_of(design['schedule']) == SCHEDULES
    assert schema().node('recorder')['topics'].default == list(TOPIC_TYPES)
    # DesignSpec's defaults (the Python API) are the parameters' (0: automatic there is None)
    spec = DesignSpec(A=[[0.0]], B=[[1.0]])
    for name in ('u_max', 'gamma0', 'T', 'T_c', 'margin', 'eta', 'schedule', 'law'):
        assert (getattr(spec, name) or 0.0) == design[name].default, name
    assert spec.omega.D == design['D'].default
    assert design['omega'].default == 'ball'


def test_descriptors_show_ranges_read_only_and_constraints():
    from ptstab_ros.node_parameters import descriptor
    from rcl_interfaces.msg import ParameterType
    controller, plant = schema().node('controller'), schema().node('plant')
    d = descriptor(controller['D'])
    assert (d.type, d.read_only) == (ParameterType.PARAMETER_DOUBLE, False)
    assert [(r.from_value, r.to_value) for r in d.floating_point_range] == [(0.0, math.inf)]
    assert d.additional_constraints == '> 0' and d.description == controller['D'].description
    n = descriptor(plant['n'])
    assert n.read_only and [(r.from_value, r.to_value, r.step) for r in n.integer_range] \
        == [(0, 10000, 1)]
    mode = descriptor(plant['mode'])
    assert not mode.floating_point_range and not mode.integer_range
    assert mode.additional_constraints == 'one of: lockstep, realtime'
    assert descriptor(controller['A']).type == ParameterType.PARAMETER_DOUBLE_ARRAY


def test_validator_objects_state_what_they_expect():
    assert Validator('bounds<>', (1e-9, 3600.0)).expects() == 'within [1e-09, 3600]'
    assert Validator('gt<>', (0.0,)).bounds() == (0.0, math.inf)
    assert Validator('one_of<>', (['x'],)).bounds() is None


def test_cli_param_is_checked_by_the_schema(capsys):
    from ptstab_ros import cli
    assert cli.main(['design', '--param', 'u_max=0', '--quiet']) == 2
    assert capsys.readouterr().err.strip() == \
        'ptstab design: error: --param u_max=0: u_max must be > 0, got 0.0'
    assert cli.main(['design', '--param', 'Eta=2', '--quiet']) == 2
    err = capsys.readouterr().err
    assert "--param Eta=2: no parameter 'Eta'; the parameters are: A, " in err
    assert cli.main(['design', '--param', 'mode=fast', '--quiet']) == 2
    assert "unknown mode 'fast'; expected one of: lockstep, realtime" in capsys.readouterr().err
