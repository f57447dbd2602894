# SPDX-License-Identifier: Apache-2.0
"""
The bad controller parameters of the tests: at start-up (`-p` overrides) and at run time.

BAD_DESIGNS: id -> (start-up overrides of the paper example, run-time (name, value) or None,
a regular expression the one line / the refusal's reason must match). test_controller_startup.py
checks every start-up case in process through ``controller_node.start_node`` (the path of the
executable's start-up); test_robustness.py runs STARTUP_OVER_DDS as executables (exit 2, one
stderr line) and every run-time case against a running controller over DDS.
"""
from __future__ import annotations

from typing import Any

_ZERO16 = [0.0] * 16
_RHP = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -2.0, 2.0]
_NAN = float('nan')
_INF = float('inf')
# id: (start-up overrides, run-time (name, value) or None, what the one line / reason must say)
BAD_DESIGNS: dict[str, tuple[list[str], tuple[str, Any] | None, str]] = {
    'uncontrollable': (['n:=2', 'A:=[0.0, 0.0, 0.0, 0.0]', 'B:=[1.0, 1.0]'],
                       ('A', _ZERO16), r'\(A, B\) is not controllable'),
    'rhp_eigenvalue': ([f'A:={_RHP}'], ('A', _RHP),
                       r'A has eigenvalue\(s\) 1\+1j, 1-1j with positive real part'),
    'A_size': ([f'A:={[0.0] * 15}'], ('A', [0.0] * 15), r'A must have n\*n = 16 entries'),
    'B_size': (['B:=[0.0, 0.0, 1.0]'], ('B', [0.0, 0.0, 1.0]), r'B must have n\*m entries'),
    'A_nan': ([f'A:={[".nan"] + [0.0] * 15}'.replace("'", '')], ('A', [_NAN] + [0.0] * 15),
              r'A has a non-finite entry nan'),
    'B_inf': (['B:=[0.0, 0.0, 0.0, .inf]'], ('B', [0.0, 0.0, 0.0, _INF]),
              r'B has a non-finite entry inf'),
    'D_nan': (['D:=.nan'], ('D', _NAN), r'\bD\b.*nan'),
    'D_zero': (['D:=0.0'], ('D', 0.0), r'\bD must be > 0, got 0\.0'),
    # At run time rclpy's range check answers first, in its own words.
    'D_negative': (['D:=-1.0'], ('D', -1.0), r'\bD must be > 0, got -1\.0|\bD out of range'),
    'gamma0_not_admissible': (['gamma0:=0.5'], ('gamma0', 0.5),
                              r'gamma0 = 0.5 is not admissible.*largest admissible gamma0 is '
                              r'0\.08569'),
    'T_below_bound': (['T:=10.0'], ('T', 10.0), r'T = 10 is below the certified bound.*63\.67'),
    'T_inf': (['T:=.inf'], ('T', _INF), r'T must be finite'),
    'T_c_not_below_T': (['T_c:=64.0'], ('T_c', 64.0), r'T_c must satisfy 0 < T_c < T = 64'),
    'eta_negative': (['eta:=-1.0'], ('eta', -1.0), r'\beta\b.*-1'),
    'eta_inf': (['eta:=.inf'], ('eta', _INF), r'eta must be (a )?finite'),
    'u_max_zero': (['u_max:=0.0'], ('u_max', 0.0), r'u_max must be > 0'),
    'u_max_negative': (['u_max:=-1.0'], ('u_max', -1.0), r'\bu_max\b.*-1'),
    'schedule_unknown': (['schedule:=bogus'], ('schedule', 'bogus'),
                         r"unknown schedule 'bogus'; expected one of: refined, reciprocal"),
    'law_unknown': (['law:=bogus'], ('law', 'bogus'),
                    r"unknown law 'bogus'; expected one of: xie_zhou"),
    'omega_unknown': (['omega:=bogus'], ('omega', 'bogus'), r"unknown omega 'bogus'"),
    # At run time rclpy's own type check answers, without the parameter's name.
    'D_wrong_type': (['D:=two'], ('D', 'two'),
                     r"parameter 'D' to 'two' of type 'STRING'|Wrong parameter type, "
                     r"expected 'Type.DOUBLE' got 'Type.STRING'"),
    # ROS reads 1e-6 as a string and 2 as an integer: the line says how to write a double.
    'epsilon_as_string': (['epsilon:=1e-6'], None,
                          r"'epsilon' to '1e-6' of type 'STRING', expecting type 'DOUBLE': "
                          r'write 1\.0e-6 \(ROS reads a number without'),
    'D_as_integer': (['D:=2'], None,
                     r"'D' to '2' of type 'INTEGER', expecting type 'DOUBLE': write 2\.0 for "
                     r'a double'),
    'stale_timeout_zero': (['stale_timeout:=0.0'], ('stale_timeout', 0.0),
                           r'stale_timeout must be > 0, got 0\.0'),
    'maneuver_start_negative': (['maneuver_start:=-5.0'], ('maneuver_start', -5.0),
                                r'maneuver_start must be -1'),
    'n_read_only': ([], ('n', 2), r'read-only parameter: n\b'),
}
STARTUP_CASES = [k for k, v in BAD_DESIGNS.items() if v[0]]
RUNTIME_CASES = [k for k, v in BAD_DESIGNS.items() if v[1] is not None]
# One case per branch of the executable's refusal (controller_node.main): a design the
# worker refuses, a parameter rclpy refuses, a command-line type refused before rclpy, a
# configure refusal (autostart) with the design worker running (T = inf: it once hung after
# its line).
STARTUP_OVER_DDS = ['uncontrollable', 'D_wrong_type', 'epsilon_as_string', 'T_inf']
