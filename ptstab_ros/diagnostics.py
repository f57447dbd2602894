# SPDX-License-Identifier: Apache-2.0
"""
The nodes' /diagnostics reports: the controller's and the one-writer check's (no rclpy).

:func:`controller_report` gives (level, message, values) as plain Python; :func:`to_status`
turns it into a diagnostic_msgs/DiagnosticStatus. Counters of drops and non-finite inputs
count since the previous report (the caller keeps the previous counters).
"""
from __future__ import annotations

from typing import Any, Mapping

from ptstab_ros.controller_core import ControllerCore, COUNTERS, rate_warning
from ptstab_ros.protocol import NS_PER_S

__all__ = ['controller_report', 'DIAGNOSTIC_NAME', 'ERROR', 'OK', 'PLANT_DIAGNOSTIC_NAME',
           'publishers_report', 'to_status', 'WARN']

DIAGNOSTIC_NAME = 'ptstab_ros/controller'
PLANT_DIAGNOSTIC_NAME = 'ptstab_ros/plant'
OK, WARN, ERROR = 0, 1, 2
_DROPS = ('dropped_length', 'dropped_nonfinite', 'dropped_stamp', 'dropped_joints')


def controller_report(core: ControllerCore, reported: Mapping[str, int],
                      configure_error: str = '', build: Mapping[str, Any] | None = None,
                      publishers: Mapping[str, Any] | None = None
                      ) -> tuple[int, str, list[tuple[str, Any]]]:
    """
    Return (level, message, [(key, value), ...]) of the controller's state.

    `reported`: the counters of the previous report. `build`: the last design build
    (request, verdict, seconds, in_progress). `publishers`: the one-writer check of ``state``
    (extra publishers' nodes, refused messages).
    """
    c = core.counters
    since = {k: c[k] - reported.get(k, 0) for k in COUNTERS}
    phase = core.phase
    level = OK
    if phase == 'stale' or any(since[k] for k in _DROPS):
        level = WARN
    message = phase
    if since['slow_samples'] and level == OK:
        level = WARN
        message = f'{phase}: {since["slow_samples"]} state intervals above the certified ' \
                  'sample time'
    rate = core.frozen_loop_at_rate()
    if rate is not None and not rate[1] < 1.0 and level == OK:
        level = WARN
        message = f'{phase}: {rate_warning(*rate)}'
    if since['nonfinite_inputs']:
        level = ERROR
    values: list[tuple[str, Any]] = [('phase', phase)]
    active = core.active
    if active is not None:
        d = active.design
        values += [('gamma0', d.gamma0), ('T', d.T), ('T_c', d.T_c),
                   ('gamma_c', d.gamma_c), ('delta_c', d.delta_c), ('T_f', d.T_f),
                   ('eta', active.eta), ('law', d.law), ('schedule', d.schedule),
                   ('design_pending', core.pending is not None)]
        cert = active.certificate
        if cert is not None:
            values += [('sample_time', cert.sample_time),
                       ('epsilon_certified', cert.epsilon_certified),
                       ('eta_max', cert.eta_max),
                       ('max_state_interval', core.max_interval_ns / NS_PER_S)]
        if rate is not None:
            values += [('state_interval', rate[0]), ('frozen_loop_spectral_radius', rate[1])]
    elif configure_error:
        level = ERROR
        message = f'{phase}: configure failed: {configure_error}'
        values.append(('configure_error', configure_error))
    if build:
        values += [(f'design_build_{k}', v) for k, v in build.items()]
        if build.get('in_progress'):
            message += f'; building a design ({build.get("request", "")})'
    level, message = publishers_report(level, message, values, publishers)
    values += list(c.items())
    return level, message, values


def publishers_report(level: int, message: str, values: list[tuple[str, Any]],
                      publishers: Mapping[str, Any] | None) -> tuple[int, str]:
    """
    Add the one-writer check (ptstab_ros.one_writer.OneWriter.report) to a report.

    A second publisher is an ERROR naming its node (WARN with allow_multiple_publishers);
    appends to `values` and returns (level, message).
    """
    if not publishers:
        return level, message
    values += [('followed_publisher', publishers.get('followed', '')),
               ('refused_messages', publishers.get('refused', 0))]
    if not publishers.get('extra'):
        return level, message
    topic = publishers.get('topic', 'state')
    extra = ', '.join(publishers['extra'])
    values.append(('extra_publishers', extra))
    if publishers.get('allowed'):
        return (max(level, WARN), f'{message}; several publishers on {topic}: {extra} '
                                  '(followed: allow_multiple_publishers)')
    return ERROR, (f'{message}; a second publisher on {topic}: {extra} '
                   '(refused; allow_multiple_publishers:=true follows it)')


def to_status(level: int, message: str, values: list[tuple[str, Any]], name: str,
              hardware_id: str) -> Any:
    """Return the report as a diagnostic_msgs/DiagnosticStatus."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    return DiagnosticStatus(level=bytes([level]), name=name, hardware_id=hardware_id,
                            message=message,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values])
