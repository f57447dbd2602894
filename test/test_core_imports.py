# SPDX-License-Identifier: Apache-2.0
"""
ptstab_ros/core: no import cycle, and no module uses another module's private names.

Read from the sources (AST), so every import counts: at module level, inside functions and
under TYPE_CHECKING. A private name is one with a leading underscore (dunders excepted); a
module may use its own (``self._x``, or ``other._x`` where one of its classes defines _x and
no other module's class does) but no other module's, neither imported nor as an attribute
(``ple._frame(g)``, ``ple._M``, ``getattr(ple, '_pi_table')``, ``ple._pi_table = t``).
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


def _class_private_names(tree: ast.Module) -> set[str]:
    """
    Return the private attribute names the module's classes define.

    Methods and class attributes in a class body, and attributes a method sets on self or cls.
    A module-level function or variable, or an attribute set on another object
    (``ple._x = 1``), defines no attribute of the module's objects.
    """
    own = set()
    for cls in (node for node in ast.walk(tree) if isinstance(node, ast.ClassDef)):
        for stmt in cls.body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                own.add(stmt.name)
            elif isinstance(stmt, (ast.Assign, ast.AnnAssign)):
                targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
                own.update(node.id for target in targets for node in ast.walk(target)
                           if isinstance(node, ast.Name))
        own.update(node.attr for node in ast.walk(cls)
                   if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
                   and isinstance(node.value, ast.Name) and node.value.id in ('self', 'cls'))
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


def _foreign_private_uses(trees: dict[str, ast.Module]) -> list[str]:
    """
    Return each use of a private attribute that is not the module's own.

    obj._x (on anything but self, cls or super()) is the module's own where one of its classes
    defines _x and no class of another core module does: the owner of obj is not known from
    the source, so a name two modules define is read as the other's.
    """
    owners = {name: _class_private_names(tree) for name, tree in trees.items()}
    found = []
    for name, tree in trees.items():
        others = set().union(*(own for other, own in owners.items() if other != name))
        found += [f'{name}.py:{line}: .{attr}' for line, attr in _private_uses(tree)
                  if attr not in owners[name] or attr in others]
    return found


def test_no_private_attribute_of_another_module_is_used():
    assert not _foreign_private_uses(_trees())


def test_the_check_finds_the_frames_of_nested_ple_read_through_private_names():
    # framed.py and certificate.py read NestedPLE's frames and the Design through public
    # views; put the private names back in the real sources and the check must see each one.
    trees = _trees()
    framed = (CORE / 'framed.py').read_text()
    for public, private, attr in (('ple.unit_frame_solution(', 'ple._frame(', '._frame'),
                                  ('ple.homogeneous_map', 'ple._M', '._M'),
                                  ('ple.critical_frame', 'ple._crit', '._crit'),
                                  ("ple.shared_tables['pi_table'] = table",
                                   'ple._pi_table = table', '._pi_table')):
        assert public in framed, public
        broken = dict(trees, framed=ast.parse(framed.replace(public, private)))
        found = {f.split(': ')[1] for f in _foreign_private_uses(broken)}
        assert found == {attr}, (public, found)
    certificate = (CORE / 'certificate.py').read_text() + (
        '\n\nclass _Probe:\n    def __init__(self, design):\n        self._M = design.ple._M\n'
        '        self._crit = design.ple._crit\n        self._gamma0 = design._gamma0()\n')
    broken = dict(trees, certificate=ast.parse(certificate))
    assert sorted(f.split(': ')[1] for f in _foreign_private_uses(broken)) \
        == ['._M', '._crit', '._gamma0']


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
    assert not _foreign_private_uses({'own': own})
    # A module-level _frame, a local _M or an attribute stored on another object does not
    # make ple._frame, ple._M or ple._t the module's own; a name another module's class
    # defines (_crit) is that module's even where this module's class defines it too.
    other = ast.parse('class NestedPLE:\n    @property\n    def _crit(self):\n'
                      '        return 1\n')
    user = ast.parse('def _frame(g):\n    return g\n'
                     'class F:\n    def __init__(self, ple):\n        self._crit = ple._crit\n'
                     'def f(ple):\n    _M = ple._M\n    ple._t = _M\n    return ple._frame(1.0)\n')
    found = _foreign_private_uses({'ple': other, 'framed': user})
    assert sorted(f.split(': ')[1] for f in found) == ['._M', '._crit', '._frame', '._t']


def test_the_nodes_start_without_scipy_optimize_and_integrate():
    """
    The nodes' modules import neither scipy.optimize nor scipy.integrate (0.3-0.5 s each).

    Every node process, and the controller's design worker's forkserver (which preloads
    controller_core), pays for its imports at start-up; the design and the offline loop
    import those scipy packages where they use them (core/dop853.py). A fresh interpreter:
    this process has imported them already.
    """
    import subprocess
    import sys
    code = ('import sys; import plant_sim.plant_node, ptstab_ros.controller_node, '
            'ptstab_ros.controller_core, ptstab_ros.recorder; '
            "print(sorted(m for m in sys.modules if m.split('.')[:2] in "
            "(['scipy', 'optimize'], ['scipy', 'integrate'])))")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120, cwd=CORE.parents[1])
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]', result.stdout
