# SPDX-License-Identifier: Apache-2.0
"""
The test suite's own layout: no test module imports another test module.

Shared helpers live in helper modules of test/ (conftest.py, peers.py, loop_runs.py,
robot_run.py, rosproc.py, ...): a test module imported by another runs its module-level code
and collects its fixtures twice, and a change to one test file silently changes another.
Read from the sources (AST), so imports inside functions count too.
"""
import ast
from pathlib import Path

TEST_DIR = Path(__file__).resolve().parent


def imported_test_modules(source: str) -> set[str]:
    """Return the test_* modules a source imports, anywhere in it."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found.update(n for n in names if n.split('.')[0].startswith('test_'))
    return found


def test_no_test_module_imports_another():
    offenders = {path.name: sorted(imported_test_modules(path.read_text()))
                 for path in sorted(TEST_DIR.glob('*.py'))}
    offenders = {name: mods for name, mods in offenders.items() if mods}
    assert not offenders, f'test modules importing test modules: {offenders}'


def test_the_check_finds_imports_at_module_level_and_inside_functions():
    source = ('import os\nfrom test_a import x\n'
              'def f():\n    import test_b.sub\n    from peers import Peer\n')
    assert imported_test_modules(source) == {'test_a', 'test_b.sub'}
