# SPDX-License-Identifier: Apache-2.0
"""Bounded prescribed-time stabilization (Xie & Zhou) for ROS 2: numerics in ptstab_ros.core."""
import os as _os

# The matrices here are small (n <= a few dozen): a multi-threaded BLAS only adds contention,
# 20x slower per Lyapunov/Riccati solve on a loaded 2-core machine (measured). Must be set
# before numpy loads OpenBLAS; a user's own setting wins.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    _os.environ.setdefault(_var, '1')

__version__ = '0.1.0'
