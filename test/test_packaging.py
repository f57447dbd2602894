# SPDX-License-Identifier: Apache-2.0
"""Packaging: colcon builds the package; executables resolve as `ros2 run` resolves them."""
from __future__ import annotations

from importlib.metadata import distribution, PackageNotFoundError
import os
from pathlib import Path
import subprocess
import sys

from conftest import PAPER_EXAMPLE, REPO
import pytest
from rosproc import child_env, PACKAGE, package_prefix, resolve_executable, run_node

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

EXECUTABLES = ['controller', 'plant', 'recorder', 'ptstab']


def sourced_env(setup_sh: Path, env: dict[str, str]) -> dict[str, str]:
    """`env` after sourcing a colcon setup.sh, as a user's shell would."""
    out = subprocess.run(['bash', '-c', f'. "{setup_sh}" && env -0'], env=env, check=True,
                         capture_output=True).stdout
    return dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    """Install base of a `colcon build` of this repository in a temporary workspace."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    result = subprocess.run(
        [str(colcon), 'build', '--base-paths', str(REPO), '--build-base', str(ws / 'build'),
         '--install-base', str(ws / 'install')],
        cwd=ws, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws / 'install'


def test_colcon_installs_ament_layout(colcon_install):
    prefix = colcon_install / PACKAGE
    assert (prefix / 'share/ament_index/resource_index/packages' / PACKAGE).is_file()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()
    assert (prefix / 'share' / PACKAGE / 'config/paper_example.yaml').is_file()
    assert (prefix / 'share' / PACKAGE / 'launch/closed_loop.launch.py').is_file()
    for exe in EXECUTABLES:
        assert os.access(prefix / 'lib' / PACKAGE / exe, os.X_OK), exe
    site = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}'
    # the nodes' parameter schema is package data, read through importlib.resources
    for module in ['plant_sim/integrator.py', 'plant_sim/plant_node.py',
                   'ptstab_ros/__init__.py', 'ptstab_ros/core/__init__.py',
                   'ptstab_ros/parameters.yaml']:
        assert (site / 'site-packages' / module).is_file(), module
    assert not list(site.glob('site-packages/test*')), 'tests must not be installed'


def test_colcon_installed_plant_runs_through_ament_index(colcon_install, domain_id, tmp_path):
    env = sourced_env(colcon_install / 'setup.sh',
                      child_env(domain_id, {'ROS_LOG_DIR': str(tmp_path)}))
    prefix = colcon_install / PACKAGE
    assert package_prefix(env) == str(prefix)
    assert resolve_executable('plant', env) == [str(prefix / 'lib' / PACKAGE / 'plant')]

    bad = run_node('plant', ['--ros-args', '--params-file', str(PAPER_EXAMPLE),
                             '-p', 'dt:=0.0'], env)
    assert bad.returncode == 2, bad
    assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert 'dt' in bad.stderr and 'Traceback' not in bad.stderr

    good = run_node('plant', ['--ros-args', '--params-file', str(PAPER_EXAMPLE),
                              '-p', 'mode:=realtime', '-p', 'dt:=0.01',
                              '-p', 'stop_time:=0.1'], env)
    assert good.returncode == 0, good
    assert 'plant summary: steps=10' in good.stderr
    # The sourced environment imports the installed copy, not the working tree, and the
    # installed schema.
    where = subprocess.run(
        [sys.executable, '-c', 'import plant_sim; print(plant_sim.__file__); '
         'from importlib import resources; '
         "print(resources.files('ptstab_ros').joinpath('parameters.yaml'))"],
        env=env, cwd=tmp_path, capture_output=True, text=True, check=True)
    assert all(line.startswith(str(prefix)) for line in where.stdout.splitlines()), where.stdout


@pytest.mark.parametrize('exe', ['controller', 'plant', 'recorder'])
def test_node_help_prints_usage_and_starts_nothing(exe, domain_id, tmp_path):
    # As `ros2 run ptstab_ros <exe> --help` runs it: usage on stdout, exit 0, no node (the
    # recorder would write run.mcap in the current folder), nothing on stderr.
    env = child_env(domain_id, {'ROS_LOG_DIR': str(tmp_path / 'log')})
    r = subprocess.run(resolve_executable(exe, env) + ['--help'], env=env, cwd=tmp_path,
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stderr == '', r
    assert r.stdout.startswith(f'usage: ros2 run {PACKAGE} {exe} [--ros-args'), r.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())


def test_venv_install_is_an_ament_prefix():
    """After `make venv` the venv has the same lib/<pkg>/<exe> layout as a colcon install."""
    try:
        distribution(PACKAGE)
    except PackageNotFoundError:
        pytest.skip('ptstab_ros is not installed in this interpreter (run `make venv`)')
    env = {'AMENT_PREFIX_PATH': sys.prefix}
    assert package_prefix(env) == sys.prefix
    for exe in EXECUTABLES:
        assert os.access(Path(sys.prefix) / 'lib' / PACKAGE / exe, os.X_OK), exe
    assert resolve_executable('plant', env) == [str(Path(sys.prefix) / 'lib' / PACKAGE / 'plant')]


def test_launch_file_declares_its_arguments_and_starts_the_three_nodes():
    """
    Read the launch file's AST: what it starts and takes, where launch is not installed.

    Its entry point, the arguments its docstring's command line names, and one Node per
    executable of this package; test_launch.py runs it with the official launch tools.
    """
    import ast
    source = (REPO / 'launch' / 'closed_loop.launch.py').read_text()
    tree = ast.parse(source, 'closed_loop.launch.py')
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in functions, functions
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and isinstance(node.func, ast.Name)]

    def first_args(name: str) -> list:
        return [node.args[0].value for node in calls if node.func.id == name
                and node.args and isinstance(node.args[0], ast.Constant)]

    def keywords(name: str, key: str) -> list:
        return [kw.value.value for node in calls if node.func.id == name
                for kw in node.keywords if kw.arg == key and isinstance(kw.value, ast.Constant)]
    arguments = first_args('DeclareLaunchArgument')
    assert sorted(arguments) == ['mode', 'output', 'params_file'], arguments
    for argument in arguments:
        assert f'{argument}:=' in ast.get_docstring(tree), argument
    assert sorted(keywords('Node', 'executable')) == ['controller', 'plant', 'recorder']
    assert set(keywords('Node', 'package')) == {PACKAGE}
