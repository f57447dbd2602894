# SPDX-License-Identifier: Apache-2.0
"""ptstab_ros/core imports no private name (a leading underscore) of another module."""
import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / 'ptstab_ros' / 'core'


def test_no_private_name_is_imported_across_core_modules():
    found = []
    for path in sorted(CORE.glob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                found += [f'{path.name}: from {node.module} import {a.name}'
                          for a in node.names
                          if a.name.startswith('_') and not a.name.endswith('__')]
    assert not found, found
