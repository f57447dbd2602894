# SPDX-License-Identifier: Apache-2.0
"""mypy on the ROS-free core, ptstab_ros/core, with the settings of setup.cfg [mypy]."""
from mypy import api
import pytest
from rosproc import REPO


@pytest.mark.linter
def test_mypy():
    stdout, stderr, status = api.run(['--config-file', str(REPO / 'setup.cfg'),
                                      str(REPO / 'ptstab_ros' / 'core')])
    assert status == 0, f'mypy found errors (exit status {status}):\n{stdout}{stderr}'
