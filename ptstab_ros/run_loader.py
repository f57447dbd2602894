# SPDX-License-Identifier: Apache-2.0
"""
A recorded run validated against its design records, every input attributed by stamp.

:func:`load_run` reads a run file (:mod:`ptstab_ros.mcap_reader`), parses each design record
(:class:`~ptstab_ros.protocol.DesignRecord`), rebuilds its design and law and resolves which
inputs it governs: those stamped from its ``effective_from_ns`` up to the next record's. The
order in which records and inputs reached the recorder plays no part. Records of version 1
(recordings made before the records carried ``effective_from_ns``) govern the inputs logged
after them, the only attribution such a file allows.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .core.design import Design
from .core.laws import make_law
from .core.system import DesignError
from .mcap_reader import JointSeries, read_run, RunLog
from .protocol import cdr_stamp_ns, DesignRecord, DesignRecordError, INPUT, STATE

__all__ = ['LoadedRun', 'RunRecord', 'load_run', 'run_error', 'stamps_ns']

# Recorded results a rebuilt design must reproduce (relative), else the record is not its own.
_SUMMARY_CHECK = ('gamma0', 'T', 'T_c', 'gamma_c')
_SUMMARY_RTOL = 1e-9


def stamps_ns(records: list[tuple[int, bytes]]) -> NDArray[np.int64]:
    """
    ``header.stamp`` in integer ns of (log time, CDR) messages with a std_msgs/Header.

    The controller computes the maneuver time from integer nanoseconds; the float seconds of
    :class:`~ptstab_ros.mcap_reader.JointSeries` would round the stamp.
    """
    return np.array([cdr_stamp_ns(data) for _, data in records], dtype=np.int64)


@dataclass
class RunRecord:
    """
    One design record of a run with its rebuilt design and law and what it governs.

    Attributes
    ----------
    index : int
        Position in the file (0-based).
    log_time_ns : int
        When the recorder received it.
    record : DesignRecord
    design : Design
        Rebuilt from ``record.spec``.
    law : callable
        (t, x) -> (u, U) of the design at ``record.eta``.
    effective_from_ns : int or None
        Stamp of the first state whose input it governs; None: it governs none (announced at
        configure, superseded before any state).
    start_ns : int
        Maneuver start: t = stamp - start_ns.

    """

    index: int
    log_time_ns: int
    record: DesignRecord
    design: Design
    law: Any
    effective_from_ns: int | None
    start_ns: int

    @property
    def eta(self) -> float:
        """Return the record's eta."""
        return self.record.eta


@dataclass
class LoadedRun:
    """
    A run file validated against its design records, samples keyed by integer stamps.

    Attributes
    ----------
    log : RunLog
    records : list of RunRecord
        Design records in file order.
    governing : list of RunRecord
        The records that govern inputs, by effective_from_ns (file order among equal stamps:
        the later one governs).
    n, m : int
    state_ns, state_log, x : unique state stamps (first occurrence, file order), their log
        times and states
    state_repeated : int
        States whose stamp was seen before (a lockstep plant re-sends an unanswered state).
    input_ns, input_log, u : every logged input (file order)

    """

    log: RunLog
    records: list[RunRecord]
    governing: list[RunRecord]
    n: int
    m: int
    state_ns: NDArray[np.int64]
    state_log: NDArray[np.int64]
    x: NDArray[np.float64]
    state_repeated: int
    input_ns: NDArray[np.int64]
    input_log: NDArray[np.int64]
    u: NDArray[np.float64]

    def __post_init__(self) -> None:
        self._from = [rec.effective_from_ns for rec in self.governing]

    @property
    def last(self) -> RunRecord:
        """Return the record in force at the end of the run (the last maneuver's design)."""
        return self.governing[-1] if self.governing else self.records[-1]

    def record_for(self, stamp_ns: int) -> RunRecord | None:
        """
        Return the record governing the input of the state stamped `stamp_ns`.

        (None: no record).
        """
        k = bisect_right(self._from, stamp_ns)
        return self.governing[k - 1] if k else None


def run_error(log: RunLog, text: str) -> ValueError:
    """Return a ValueError naming the run file."""
    return ValueError(f'{log.path}: {text}')


def _series(log: RunLog, name: str) -> JointSeries:
    try:
        return log.joint_series(name)
    except KeyError as exc:
        raise run_error(log, f"no {name!r} topic ({exc.args[0].split('; ', 1)[-1]}): "
                        'not a closed-loop run of the ptstab_ros nodes') from None


def _parse(log: RunLog, k: int, raw: dict[str, Any]) -> DesignRecord:
    try:
        return DesignRecord.from_dict(raw)
    except DesignRecordError as exc:
        text = str(exc).replace('design record', f'design record {k + 1} of {len(log.designs)}',
                                1)
        raise run_error(log, text) from None


def _build(log: RunLog, k: int, record: DesignRecord, cache: dict[str, Design]) -> Design:
    # The design does not depend on eta (the law takes it), so eta changes share one build.
    key = json.dumps({name: v for name, v in record.spec.items() if name != 'eta'},
                     sort_keys=True)
    if key not in cache:
        try:
            design = Design.from_dict({'spec': dict(record.spec)})
        except (DesignError, KeyError, TypeError, ValueError) as exc:
            raise run_error(log, f"design record {k + 1}: cannot rebuild its design from 'spec': "
                            f'{exc}') from None
        for name in _SUMMARY_CHECK:
            recorded = record.results.get(name)
            if recorded is None:
                continue
            rebuilt = getattr(design, name)
            if not math.isclose(float(recorded), rebuilt, rel_tol=_SUMMARY_RTOL):
                raise run_error(log, f'design record {k + 1}: recorded {name} = {recorded!r}, its '
                                f'spec gives {rebuilt!r}: the record does not match its spec')
        cache[key] = design
    return cache[key]


def _first_after(log_times: NDArray[np.int64], stamps: NDArray[np.int64],
                 log_time: int) -> int | None:
    """Stamp of the first message logged at or after `log_time` (None: there is none)."""
    later = np.nonzero(log_times >= log_time)[0]
    return int(stamps[later[0]]) if later.size else None


def load_run(path: str | Path) -> LoadedRun:
    """
    Read and validate a run: design records rebuilt, state/input sizes against n and m.

    Raises
    ------
    ValueError
        Not a run file, no usable design record, or samples of another system (the message
        names the mismatch). A truncated file warns
        (:class:`~ptstab_ros.mcap_reader.TruncatedRunWarning`) and loads.

    """
    log = read_run(path)
    cache: dict[str, Design] = {}
    states = _series(log, STATE)
    inputs = _series(log, INPUT)
    if len(states) == 0:
        raise run_error(log, 'no state samples')
    state_ns = stamps_ns(log.raw[log.topic(STATE)])
    input_ns = stamps_ns(log.raw[log.topic(INPUT)])

    records = []
    for k, logged in enumerate(log.designs):
        record = _parse(log, k, logged.design)
        design = _build(log, k, record, cache)
        log_time = logged.log_time_ns if logged.log_time_ns is not None else 0
        effective = record.effective_from_ns
        if effective is None:
            # Version 1: it governs the inputs logged after it.
            effective = _first_after(inputs.log_time, input_ns, log_time)
        elif effective < 0:
            effective = None
        start_ns = record.maneuver_start_ns
        if start_ns < 0:
            # Unresolved (-1): the maneuver started at the first state after the record.
            first = _first_after(states.log_time, state_ns, log_time)
            start_ns = int(state_ns[0]) if first is None else first
        records.append(RunRecord(k, log_time, record, design, make_law(design, record.eta),
                                 effective, start_ns))
    n, m = records[0].design.n, records[0].design.m
    for rec in records[1:]:
        if (rec.design.n, rec.design.m) != (n, m):
            raise run_error(log, f'design record {rec.index + 1} is for n = {rec.design.n}, '
                            f'm = {rec.design.m}, record 1 for n = {n}, m = {m}')
    for topic, series, size, letter, what in ((STATE, states, n, 'x', 'n'),
                                              (INPUT, inputs, m, 'u', 'm')):
        names = series.names
        if len(names) != size or np.isnan(series.values).any():
            raise run_error(log, f'{topic} messages carry '
                            f"{len(names)} values ({', '.join(names)}), the design has "
                            f'{what} = {size} ({letter}1..{letter}{size}): a run of another '
                            'system, or a message with a missing entry')
    # sorted() is stable: among records of one stamp the later in the file governs.
    governing = sorted((rec for rec in records if rec.effective_from_ns is not None),
                       key=lambda rec: rec.effective_from_ns)

    _, first = np.unique(state_ns, return_index=True)
    first.sort()
    return LoadedRun(
        log=log, records=records, governing=governing, n=n, m=m,
        state_ns=state_ns[first], state_log=states.log_time[first], x=states.values[first],
        state_repeated=len(state_ns) - len(first),
        input_ns=input_ns, input_log=inputs.log_time, u=inputs.values)
