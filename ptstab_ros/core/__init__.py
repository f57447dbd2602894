# SPDX-License-Identifier: Apache-2.0
"""
The ROS-free numerics of ptstab_ros: design, simulate and margin (docs/api.md).

``design(A, B, D=1.0)`` (or ``design(sys)`` with a python-control StateSpace) returns the
certified design, ``simulate(design, x0)`` the closed loop, ``margin(design)`` how
conservative the certified T is. The modules below hold the parts: ``design`` (the Design
and its run table), ``initial_sets``, ``law_designs``, ``ple`` (the nested PLEs), ``framed``,
``certificate``, ``run_table`` and ``laws`` (the run stage), ``simulate`` (its integrator
in ``dop853``), ``conservatism`` (what ``margin`` reports), ``params``, ``constants`` (the
tuning constants).
"""
# The functions design and simulate share their names with modules of this package:
# api imports those modules first, so the names bound here are the functions (a module
# imported for the first time would replace the package attribute of its name).
from .api import Ball, design, DesignError, Ellipsoid, margin, PointSet, simulate

__all__ = ['design', 'simulate', 'margin', 'Ball', 'Ellipsoid', 'PointSet', 'DesignError']
