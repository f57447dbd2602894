# SPDX-License-Identifier: Apache-2.0
"""
ptstab_ros/core: no import cycle, and no module uses another module's private names.

Read from the sources (AST), so every import counts: at module level, inside functions and
under TYPE_CHECKING. A private name is one with a leading underscore (dunders excepted); a
module may use its own (``self._x`` of another instance of its classes) but no other
module's, neither imported nor as an attribute (``obj._x``, ``getattr(obj, '_x')``).
"""
import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / 'ptstab_ros' / 'core'
PACKAGE = 'ptstab_ros.core'


def _private(name: str) -> bool:
    return name.startswith('_') and not name.endswith('__')


def _trees() -> dict[str, ast.Module]:
    return {path.stem: ast.parse(path.read_text(), str(path))
            for path in sorted(CORE.glob('*.py'))}


def _core_imports(module: str, tree: ast.Module, modules: set[str]) -> set[str]:
    """Return the core modules `module` imports, anywhere in its source."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                base = node.module or ''
            elif node.level == 0 and (node.module or '').split('.')[:2] == PACKAGE.split('.'):
                base = node.module[len(PACKAGE) + 1:]
            else:
                continue   # another package, or ptstab_ros itself (from .. import)
            if base:
                out.add(base.split('.')[0])
            else:   # from . import x
                out.update(a.name for a in node.names)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith(PACKAGE + '.'):
                    out.add(a.name[len(PACKAGE) + 1:].split('.')[0])
    return (out & modules) - {module}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return each import cycle once, as the modules on it (depth-first search)."""
    found, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 'open'
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 'open':
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path)
        path.pop()
        state[node] = 'done'
    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return found


def _own_private_names(tree: ast.Module) -> set[str]:
    """Return the private names a module defines: top-level, in classes, attributes it sets."""
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
    return {name for name in own if _private(name)}


def _private_uses(tree: ast.Module) -> list[tuple[int, str]]:
    """Return (line, name) of each private attribute used on something but self or cls."""
    uses = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            if isinstance(base, ast.Name) and base.id in ('self', 'cls'):
                continue
            if isinstance(base, ast.Call) and isinstance(base.func, ast.Name) \
                    and base.func.id == 'super':
                continue
            uses.append((node.lineno, node.attr))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ('getattr', 'setattr', 'hasattr', 'delattr') \
                and len(node.args) > 1 and isinstance(node.args[1], ast.Constant) \
                and isinstance(node.args[1].value, str) and _private(node.args[1].value):
            uses.append((node.lineno, node.args[1].value))
    return uses


def test_no_private_name_is_imported_across_core_modules():
    found = []
    for name, tree in _trees().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                found += [f'{name}.py: from {node.module} import {a.name}'
                          for a in node.names if _private(a.name)]
    assert not found, found


def test_no_import_cycle_in_core():
    trees = _trees()
    modules = set(trees)
    graph = {name: _core_imports(name, tree, modules) for name, tree in trees.items()}
    assert graph['design'] >= {'laws', 'law_designs', 'run_table'}   # the scan sees imports
    assert not _cycles(graph), _cycles(graph)


def test_no_private_attribute_of_another_module_is_used():
    # Module privacy: obj._x is allowed where the module itself defines _x (its own classes'
    # attributes), not where only another module does.
    found = []
    for name, tree in _trees().items():
        own = _own_private_names(tree)
        found += [f'{name}.py:{line}: ._{attr[1:]}' for line, attr in _private_uses(tree)
                  if attr not in own]
    assert not found, found


def test_the_checks_find_what_they_look_for():
    # A cycle, an imported private name and a foreign private attribute, in made-up sources.
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}}) == [['a', 'b', 'c', 'a']]
    assert not _cycles({'a': {'b'}, 'b': {'c'}, 'c': set()})
    tree = ast.parse('from .ple import NestedPLE\n'
                     'def f(ple):\n    from .design import Design\n'
                     '    return ple._frame(1.0), getattr(ple, "_pi"), Design\n')
    assert _core_imports('framed', tree, {'ple', 'design', 'framed'}) == {'ple', 'design'}
    assert sorted(attr for _, attr in _private_uses(tree)) == ['_frame', '_pi']
    own = ast.parse('class A:\n    def __init__(self):\n        self._x = 1\n'
                    'def g(a):\n    return a._x\n')
    assert [a for _, a in _private_uses(own) if a not in _own_private_names(own)] == []
