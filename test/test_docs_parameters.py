# SPDX-License-Identifier: Apache-2.0
"""docs/parameters.md's parameter tables are the ones generated from the schema (in-process)."""
from ptstab_ros import param_docs
from ptstab_ros.param_schema import parse, schema
import pytest
import yaml


def test_the_page_holds_the_generated_tables():
    text = param_docs.PAGE.read_text(encoding='utf-8')
    assert param_docs.page_with_tables(text) == text, (
        'docs/parameters.md is out of date: python -m ptstab_ros.param_docs --write')
    assert text.count(param_docs.BEGIN) == 1 and text.count(param_docs.END) == 1


def test_the_tables_are_generated_from_the_schema():
    source = parse(yaml.safe_load("""
shared: &shared
  k:
    type: double
    default_value: 2.0
    description: "a shared | gain"
    validation: {gt<>: [0.0], lt_eq<>: [5.0]}
controller:
  <<: *shared
  A: {type: double_array, description: required matrix}
plant:
  <<: *shared
  x0: {type: double_array, default_value: [], description: start}
  mode: {type: string, default_value: fast, read_only: true, description: how,
         validation: {one_of<>: [[fast, slow]]}}
recorder: {}
"""))
    assert param_docs.table('plant', source).splitlines() == [
        '### plant',
        '',
        '| parameter | type | default | valid values | takes effect | description |',
        '|---|---|---|---|---|---|',
        '| k | double | 2.0 | > 0, <= 5 | live | a shared \\| gain |',
        "| mode | string | 'fast' | one of: fast, slow | start-up (read-only) | how |",
        '| x0 | double[] | unset |  | next ~/reset | start |',
    ]
    assert '| A | double[] | required |  | next ~/start | required matrix |' \
        in param_docs.table('controller', source)
    generated = param_docs.tables(source)
    assert 'k: one entry (block `shared`) for controller and plant.' in generated
    assert generated.startswith(param_docs.BEGIN) and generated.endswith(param_docs.END + '\n')
    page = f'# Title\n\nprose\n\n{param_docs.BEGIN}\nold\n{param_docs.END}\n\nafter\n'
    assert param_docs.page_with_tables(page, source) == \
        f'# Title\n\nprose\n\n{generated}\nafter\n'


def test_every_parameter_of_every_node_is_in_the_page():
    text = param_docs.PAGE.read_text(encoding='utf-8')
    for node, params in schema().nodes.items():
        rows = text.split(f'### {node}\n', 1)[1].strip().split('\n\n')[0].splitlines()[2:]
        assert [row.split(' | ')[0][2:] for row in rows] == sorted(params), node


def test_a_page_without_the_markers_is_refused():
    with pytest.raises(ValueError, match='the page has no generated part'):
        param_docs.page_with_tables('# no tables\n')


def test_the_command_prints_the_tables(capsys):
    assert param_docs.main([]) == 0
    assert capsys.readouterr().out == param_docs.tables()


@pytest.mark.parametrize('node', param_docs.NODES)
def test_help_lists_every_parameter_and_exits_0(node, capsys):
    with pytest.raises(SystemExit) as done:
        param_docs.exit_on_help(node, [node, '--help', '--ros-args', '-p', 'eta:=1.0'])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f'usage: ros2 run ptstab_ros {node} [--ros-args')
    params = schema().node(node)
    listed = [line.split()[0] for line in out.splitlines() if line.startswith('  ')]
    assert listed == sorted(params)
    for name, p in params.items():
        assert p.description in out, name
    # Not help: no flag before --ros-args ('--help' here is a parameter value).
    param_docs.exit_on_help(node, [node, '--ros-args', '-p', 'output:=--help'])
    param_docs.exit_on_help(node, [node])
    assert capsys.readouterr().out == ''
