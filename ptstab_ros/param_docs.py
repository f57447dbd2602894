# SPDX-License-Identifier: Apache-2.0
"""
The parameter tables of docs/parameters.md, generated from the schema (ptstab_ros.param_schema).

    python -m ptstab_ros.param_docs           print the tables
    python -m ptstab_ros.param_docs --write   replace them in docs/parameters.md (source tree)

The tables sit between :data:`BEGIN` and :data:`END` in the page; test/test_docs_parameters.py
checks that they are the generated text.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
from typing import Sequence

from ptstab_ros.controller_core import DESIGN_CHANGE_PARAMETERS
from ptstab_ros.param_schema import NODES, Parameter, Schema, schema

__all__ = ['BEGIN', 'END', 'exit_on_help', 'PAGE', 'page_with_tables', 'table', 'tables',
           'takes_effect', 'usage']

PAGE = Path(__file__).resolve().parents[1] / 'docs' / 'parameters.md'
BEGIN = ('<!-- generated from ptstab_ros/parameters.yaml by '
         '`python -m ptstab_ros.param_docs --write`: edit the schema, not the tables -->')
END = '<!-- end of the generated tables -->'
TYPE_NAMES = {'bool': 'bool', 'int': 'integer', 'double': 'double', 'string': 'string',
              'bool_array': 'bool[]', 'int_array': 'integer[]', 'double_array': 'double[]',
              'string_array': 'string[]'}
# When a change the node accepts applies, as its parameter callbacks apply it (the controller:
# a design change at the next ~/start; the plant: plant_sim.plant_node).
_PLANT_TIMING = {'x0': 'next ~/reset', 'A': 'live (same size)', 'B': 'live (same size)'}


def takes_effect(node: str, param: Parameter) -> str:
    """Return when a change of `param` on `node` applies (the tables' "takes effect")."""
    if param.read_only:
        return 'start-up (read-only)'
    if node == 'controller' and param.name in DESIGN_CHANGE_PARAMETERS:
        return 'next ~/start'
    if node == 'plant':
        return _PLANT_TIMING.get(param.name, 'live')
    return 'live'


def _default(param: Parameter) -> str:
    if param.required:
        return 'required'
    if param.is_array and not param.default:
        return 'unset'
    return repr(param.default)


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def table(node: str, source: Schema | None = None) -> str:
    """Return the Markdown table of `node`'s parameters, sorted by name."""
    params = (source or schema()).node(node)
    out = [
        f'### {node}',
        '',
        '| parameter | type | default | valid values | takes effect | description |',
        '|---|---|---|---|---|---|',
    ]
    for name in sorted(params):
        p = params[name]
        cells = (name, TYPE_NAMES[p.kind], _default(p), p.expects(), takes_effect(node, p),
                 p.description)
        out.append('| ' + ' | '.join(_cell(c) for c in cells) + ' |')
    return '\n'.join(out)


# What each node does, the first line of its --help.
_PURPOSE = {
    'controller': 'Publishes the saturated input u = sat(-(1/2 + eta) B^T P(gamma(t)) x) of the'
                  ' certified design for each state it receives.',
    'plant': 'Integrates dx/dt = A x + B u (inputs held between states) and publishes the state.',
    'recorder': 'Records the run (states, inputs, design records, diagnostics) to an MCAP file.',
}


def usage(node: str, source: Schema | None = None) -> str:
    """Return the --help text of executable `node`: how to start it and its parameters."""
    params = (source or schema()).node(node)
    out = [f'usage: ros2 run ptstab_ros {node} [--ros-args [-p NAME:=VALUE]...'
           ' [--params-file FILE]]', '', _PURPOSE[node], '',
           f'parameters (docs/parameters.md; at run time: ros2 param set /{node} NAME VALUE):']
    width = max(len(name) for name in params)
    for name in sorted(params):
        p = params[name]
        facts = [TYPE_NAMES[p.kind], _default(p)]
        if p.expects():
            facts.append(p.expects())
        facts.append(takes_effect(node, p))
        out.append(f'  {name:<{width}}  {p.description} ({"; ".join(facts)})')
    return '\n'.join(out)


def exit_on_help(node: str, args: Sequence[str] | None = None) -> None:
    """
    Print usage(node) and exit 0 when the arguments outside --ros-args ask for help.

    `args` as rclpy.init takes them (the program name first; None: sys.argv).
    """
    argv = list(sys.argv if args is None else args)[1:]
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    if '-h' in argv or '--help' in argv:
        try:
            print(usage(node), flush=True)
        except BrokenPipeError:
            # A reader that stopped early (`--help | head`): no traceback at exit.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0)


def _shared(source: Schema) -> str:
    lines = []
    for block, params in source.blocks.items():
        users = [node for node in NODES
                 if any(source.node(node).get(name) is p for name, p in params.items())]
        if len(users) > 1:
            lines.append(f"{', '.join(sorted(params))}: one entry (block `{block}`) for "
                         f"{' and '.join(users)}.")
    return '\n'.join(lines)


def tables(source: Schema | None = None) -> str:
    """Return the generated part of the page: the shared entries and one table per node."""
    source = source or schema()
    parts = [BEGIN, _shared(source)] + [table(node, source) for node in NODES] + [END]
    return '\n\n'.join(part for part in parts if part) + '\n'


def page_with_tables(text: str, source: Schema | None = None) -> str:
    """Return the page `text` with the part between BEGIN and END generated anew."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f'the page has no generated part ({BEGIN} ... {END})')
    return text[:start] + tables(source) + text[end + len(END) + 1:]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m ptstab_ros.param_docs',
                                     description=__doc__.splitlines()[1])
    parser.add_argument('--write', action='store_true',
                        help=f'replace the tables in {PAGE.name} (source tree)')
    args = parser.parse_args(argv)
    if not args.write:
        sys.stdout.write(tables())
        return 0
    PAGE.write_text(page_with_tables(PAGE.read_text(encoding='utf-8')), encoding='utf-8')
    print(f'wrote the parameter tables of {PAGE}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
