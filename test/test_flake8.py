# SPDX-License-Identifier: Apache-2.0
"""ament_flake8 on the package, the simulator, the tests, the benchmarks, launch and setup.py."""
from ament_flake8.main import main_with_errors
from conftest import LINT_PATHS
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=LINT_PATHS)
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
