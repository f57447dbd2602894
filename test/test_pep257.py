# SPDX-License-Identifier: Apache-2.0
"""ament_pep257 on the package, the simulator, the tests, the benchmarks, launch and setup.py."""
from ament_pep257.main import main
from conftest import LINT_PATHS
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=LINT_PATHS)
    assert rc == 0, 'Found code style errors / warnings'
