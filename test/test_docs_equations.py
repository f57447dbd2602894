# SPDX-License-Identifier: Apache-2.0
"""
The page docs/equations.md cites only files and names that exist.

Each backquoted path (a token with a '/') must be a file of the repository; each backquoted
name after it, in the same table cell or line, must be defined in that file: a def, a class
or an assignment, and ``Class.member`` a def, an assignment or a ``self.member`` assignment in
that class. The label column (LaTeX labels of the paper) is not code and is not checked.
"""
import ast
from functools import lru_cache
from pathlib import Path
import re

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGE = REPO / 'docs' / 'equations.md'
# The paper numbers its equations (1)-(54) consecutively, the appendix included.
EQUATIONS = 54
CHECKED_COLUMNS = ('Package', 'Test')
TOKEN = re.compile(r'`([^`]+)`')
PATH = re.compile(r'^[\w.-]+(/[\w.-]+)+$')
NAME = re.compile(r'^[A-Za-z_]\w*(\.[A-Za-z_]\w*)?$')


def _targets(node: ast.AST) -> list[str]:
    """Names a statement assigns: x = ..., x: T = ..., self.x = ..."""
    if isinstance(node, ast.Assign):
        targets = node.targets
    elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
        targets = [node.target]
    else:
        return []
    out = []
    for t in targets:
        for e in (t.elts if isinstance(t, ast.Tuple) else [t]):
            if isinstance(e, ast.Name):
                out.append(e.id)
            elif isinstance(e, ast.Attribute) and isinstance(e.value, ast.Name) \
                    and e.value.id == 'self':
                out.append(e.attr)
    return out


@lru_cache(maxsize=None)
def defined(path: Path) -> tuple[frozenset, dict]:
    """(top-level names, {class: member names}) of a Python file."""
    tree = ast.parse(path.read_text())
    top, members = set(), {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            top.add(node.name)
        top.update(_targets(node))
        if isinstance(node, ast.ClassDef):
            names = set()
            for sub in ast.walk(node):
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    names.add(sub.name)
                names.update(_targets(sub))
            members[node.name] = frozenset(names)
    return frozenset(top), members


def segments() -> list[tuple[int, str]]:
    """(line number, text) of every checked table cell and every line outside the tables."""
    out, columns = [], None
    for number, line in enumerate(PAGE.read_text().splitlines(), 1):
        if not line.startswith('|'):
            columns = None
            out.append((number, line))
            continue
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if columns is None:
            columns = cells
            continue
        if set(''.join(cells)) <= set('-: '):
            continue
        out += [(number, cell) for name, cell in zip(columns, cells) if name in CHECKED_COLUMNS]
    return out


def citations() -> list[tuple[int, str, str | None]]:
    """(line, path, name or None) for every backquoted path and name of the page."""
    out = []
    for number, text in segments():
        current = None
        for token in TOKEN.findall(text):
            if PATH.match(token):
                current = token
                out.append((number, token, None))
            elif NAME.match(token):
                assert current is not None, (
                    f'docs/equations.md:{number}: `{token}` follows no file in its cell')
                out.append((number, current, token))
    return out


def test_page_cites_files_and_names():
    assert len(citations()) > 100


@pytest.mark.parametrize('line, path, name', citations())
def test_cited_file_and_name_exist(line, path, name):
    file = REPO / path
    assert file.is_file(), f'docs/equations.md:{line}: no file {path}'
    if name is None:
        return
    assert file.suffix == '.py', f'docs/equations.md:{line}: `{name}` cited in {path}'
    top, members = defined(file)
    head, _, member = name.partition('.')
    assert head in top, f'docs/equations.md:{line}: {path} defines no {head}'
    if member:
        assert member in members.get(head, ()), (
            f'docs/equations.md:{line}: {head} in {path} has no {member}')


def test_every_printed_equation_number_has_a_row():
    rows = [line.split('|')[1] for line in PAGE.read_text().splitlines()
            if line.startswith('|')]
    numbers = {int(n) for cell in rows for n in re.findall(r'\((\d+)\)', cell)}
    assert numbers == set(range(1, EQUATIONS + 1))


def test_every_test_of_test_equations_is_cited():
    tree = ast.parse((REPO / 'test' / 'test_equations.py').read_text())
    tests = {n.name for n in tree.body
             if isinstance(n, ast.FunctionDef) and n.name.startswith('test_')}
    cited = {name for _, path, name in citations() if path == 'test/test_equations.py'}
    assert tests <= cited, sorted(tests - cited)
