# SPDX-License-Identifier: Apache-2.0
"""
The controller's maneuver state machine, with no ROS in it.

:class:`ControllerCore` holds what the controller node decides per state: the phase
(unconfigured, inactive, waiting, running, frozen, stopped, stale, finalized), the maneuver in
force (:class:`Maneuver`: design, law, status table, eta, design record), the change queued for
the next state (:class:`Change`), the pending design change, the stamps and the counters.
:meth:`ControllerCore.answer` takes a state ``(stamp_ns, x)`` and returns ``(u, status)``;
the node (ptstab_ros.controller_node) only moves bytes between DDS and this object.

Live changes, ~/start, ~/stop and the lifecycle transitions only queue what changes; the next
accepted state applies it before its input is computed and hands the design record stamped
with that state to ``on_record`` (published before that state's input), so every input is
governed by the one record stamped at or before it.

:func:`build_design` is the heavy part (building and certifying a Design); it is a plain
function of the parameter values so that it runs in a worker process.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Any, Callable, Mapping

import numpy as np
from ptstab_ros.core.design import Design
from ptstab_ros.core.laws import make_law, StatusEvaluator, StepEvaluator
from ptstab_ros.core.params import certified_from_params, DESIGN_PARAMETERS
from ptstab_ros.core.system import DesignError
from ptstab_ros.one_writer import OneWriter
from ptstab_ros.protocol import DesignRecord, maneuver_time, NS_PER_S, STATE

__all__ = ['build_design', 'Change', 'ControllerCore', 'COUNTERS', 'DESIGN_CHANGE_PARAMETERS',
           'Maneuver', 'KEEP', 'SAMPLE_TIME_TOLERANCE', 'WARN_THROTTLE']

WARN_THROTTLE = 1.0
# A change of one of these builds a new design, checked at once and in force from the next
# ~/start or activate; eta changes the law live, n is read-only.
DESIGN_CHANGE_PARAMETERS = tuple(name for name in DESIGN_PARAMETERS if name not in ('eta', 'n'))
COUNTERS = ('states', 'inputs', 'dropped_length', 'dropped_nonfinite', 'dropped_stamp',
            'dropped_joints', 'reanswered', 'nonfinite_inputs', 'saturated_steps',
            'stale_events', 'maneuvers', 'slow_samples')
# A state stamp interval above the certified sample time by more than this share is outside
# the sampled-data certificate (counted as slow_samples, WARN in /diagnostics); the share
# covers the whole-ns rounding of stamps.
SAMPLE_TIME_TOLERANCE = 1e-3
# A continuous-time design's frozen loop (gain K_c after T_c) is evaluated at the observed
# state interval, binned by this relative width (a realtime loop's jitter stays in one bin:
# one eigenvalue computation per bin, not per state).
RATE_BIN = 0.02

# log(level, message): level is 'info', 'warning' or 'error'.
Log = Callable[[str, str], None]


def build_design(values: Mapping[str, Any]) -> tuple[Design, Any]:
    """
    Return (Design, Certificate or None) for the parameter values; DesignError if invalid.

    The heavy step of a configure or a design change (ptstab_ros.core.params
    .certified_from_params), run in a worker process by the node. The certificate comes back
    without its continuous-time envelope closure (it does not pickle): the controller only
    reads its numbers and ``to_dict()``.
    """
    design, certificate = certified_from_params(values)
    if certificate is not None and getattr(certificate, '_continuous', None) is not None:
        certificate = dataclasses.replace(certificate, _continuous=None)
    return design, certificate


class Maneuver:
    """The frozen snapshot one state reads: design, law, status table, eta, record."""

    __slots__ = ('design', 'law', 'status', 'step', 'eta', 'record', 'certificate', 'sample_ns')

    def __init__(self, design: Design, law: Any, eta: float, certificate: Any = None) -> None:
        self.design = design
        self.law = law
        self.status = StatusEvaluator(design)
        self.step = StepEvaluator(law, self.status)   # law and status in one table evaluation
        self.eta = eta
        self.certificate = certificate
        self.record = DesignRecord.of_design(
            design, eta, certificate=None if certificate is None else certificate.to_dict())
        dt = certificate.sample_time if certificate is not None else 0.0
        self.sample_ns = round(dt * NS_PER_S * (1 + SAMPLE_TIME_TOLERANCE)) if dt else 0

    @classmethod
    def build(cls, design: Design, eta: float, certificate: Any = None) -> 'Maneuver':
        return cls(design, make_law(design, eta), eta, certificate)

    def check_eta(self, eta: float) -> None:
        """Refuse eta above eta_max: a sampled-data certificate covers 0 <= eta <= eta_max only."""
        cert = self.certificate
        if cert is not None and cert.eta_max is not None and eta > cert.eta_max:
            raise DesignError(f'eta = {eta:g} is not certified at sample_time = '
                              f'{cert.sample_time:g} s: eta <= {cert.eta_max:g} is')

    def with_eta(self, eta: float) -> 'Maneuver':
        """Return the same design and tables with the law at another eta."""
        new = copy.copy(self)
        new.law, new.eta = make_law(self.design, eta), eta
        new.step = StepEvaluator(new.law, new.status)
        new.record = self.record.replace(eta=eta)
        return new

    def describe(self) -> str:
        d = self.design
        return (f'law={d.law} schedule={d.schedule} gamma0={d.gamma0:.6g} T={d.T:g} '
                f'T_c={d.T_c:g} gamma_c={d.gamma_c:.6g} eta={self.eta:g}')


KEEP = object()   # Change.start_ns: the maneuver start stays


class Change:
    """
    What the next accepted state puts in force before its input is computed.

    Later requests override earlier ones; the state applies it at a state boundary.
    """

    __slots__ = ('maneuver', 'start_ns', 'zero')

    def __init__(self) -> None:
        self.maneuver: Maneuver | None = None   # None: the maneuver in force stays
        self.start_ns: Any = KEEP               # None: the maneuver starts at that state
        self.zero: bool | None = None           # True: u = 0 (stopped, inactive)


def _quiet(_level: str, _message: str) -> None:
    pass


def rate_warning(dt: float, radius: float) -> str:
    """Return the warning of a continuous design run at a state interval it is unstable at."""
    return (f'the continuous-time design is not stable at the state interval {dt * 1e3:.4g} ms'
            f' after T_c (frozen-loop spectral radius {radius:.4g} >= 1: the loop does not'
            f' converge); set sample_time: {dt:.6g} for a design certified at this rate, or a'
            ' smaller eta')


class ControllerCore:
    """
    The maneuver state machine of the controller (see the module docstring).

    ``log(level, message)`` receives the log lines (warnings about dropped states already
    throttled here, one per kind and ``WARN_THROTTLE`` s); ``on_record(record)`` receives each
    design record to publish; ``clock()`` is the wall clock (s) of the stale check.
    """

    def __init__(self, log: Log = _quiet,
                 on_record: Callable[[DesignRecord], None] = lambda _record: None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.log = log
        self.on_record = on_record
        self.clock = clock
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.phase = 'unconfigured'
        self.active: Maneuver | None = None
        self.pending: Maneuver | None = None
        self.pending_changes: dict[str, Any] = {}
        self.change: Change | None = None
        self.zero = True
        self.start_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.max_interval_ns = 0
        self.last_interval_ns = 0      # between the last two accepted states
        self._rate: tuple[Any, ...] | None = None   # (design, eta, bin, interval, radius)
        self.last_state_wall = clock()
        self.stale_episode = False
        self.n = 0
        self.m = 0
        self.u = np.empty(0)
        self.status = np.empty(4)
        self._last_x = np.empty(0)
        self._warned: dict[str, float] = {}
        # The one publisher of `state` obeyed (let go after a stale_timeout of silence).
        self.writer = OneWriter(STATE, clock=clock)

    # ---------------------------------------------------------------- logging
    def warn(self, key: str, message: str, level: str = 'warning') -> None:
        """Log a warning at most once per `WARN_THROTTLE` s for each key."""
        now = self.clock()
        last = self._warned.get(key)
        if last is not None and now - last < WARN_THROTTLE:
            return
        self._warned[key] = now
        self.log(level, message)

    def frozen_loop_at_rate(self) -> tuple[float, float] | None:
        """
        (state interval in s, spectral radius of the frozen loop there) of a continuous design.

        The continuous-time design says nothing about a sampled loop: after T_c the
        zero-order-hold loop x+ = (Ad - c Bd K_c) x is stable near the origin only if that
        radius is < 1 (Design.sampled_spectral_radius; the frozen gain is the schedule's
        largest). None for a design certified at a sample time (slow_samples covers it), before
        two states, outside a maneuver (phases other than running and frozen), or for a law
        without that loop. Computed once per design, eta and interval bin (RATE_BIN), logged
        as a warning when >= 1.
        """
        snap, interval = self.active, self.last_interval_ns
        if snap is None or snap.sample_ns or interval <= 0 or \
                self.phase not in ('running', 'frozen'):
            return None
        bin_ = round(math.log(interval) / math.log1p(RATE_BIN))
        cached = self._rate
        if cached is not None and cached[0] is snap.design and cached[1:3] == (snap.eta, bin_):
            return cached[3], cached[4]
        dt = interval / NS_PER_S
        try:
            radius = snap.design.sampled_spectral_radius(dt, snap.eta)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            return None
        self._rate = (snap.design, snap.eta, bin_, dt, radius)
        if not radius < 1.0:
            self.log('warning', rate_warning(dt, radius))
        return dt, radius

    # ---------------------------------------------------------------- lifecycle
    def configure(self, maneuver: Maneuver, start_ns: int | None) -> DesignRecord:
        """
        Put `maneuver` in force, inactive (u = 0), the start queued; return its announcement.

        The announcement (effective_from_ns = -1) governs no input; the first state puts the
        design in force.
        """
        self.active = maneuver
        self._bind()
        self.pending, self.pending_changes = None, {}
        self.zero = True
        self.start_ns = None
        self.last_stamp_ns = None
        self.phase = 'inactive'
        self.change = None
        self.queue().start_ns = start_ns
        return self.record(-1, start_ns)

    def configured(self) -> bool:
        return self.active is not None

    def release(self, phase: str = 'unconfigured') -> None:
        """Drop the design and everything queued (cleanup, shutdown)."""
        self.active = self.pending = self.change = None
        self.pending_changes = {}
        self.phase = phase

    def restart(self, start_ns: int | None, activating: bool = False) -> str:
        """
        Restart the maneuver at the next state, with the pending design change if any.

        `start_ns`: the maneuver start (None: the next state's stamp). Returns the message.
        """
        assert self.active is not None
        change = self.queue()
        pending = self.pending
        applied = ''
        if pending is not None:
            change.maneuver = pending
            self.n = pending.design.n   # the size of the states to come
            applied = ', '.join(f'{k}={v}' for k, v in self.pending_changes.items())
            self.pending, self.pending_changes = None, {}
        change.start_ns = start_ns
        change.zero = False
        self.last_stamp_ns = None   # a reset plant starts its stamps again
        self.phase = 'waiting'
        self.stale_episode = False
        what = f'new design ({applied})' if pending is not None else 'unchanged design'
        message = (f'maneuver restarts at the next state with the {what}: '
                   f'{(change.maneuver or self.active).describe()}')
        self.log('info', f'activated: {message}' if activating else message)
        return message

    def stop(self, phase: str = 'stopped') -> None:
        """Answer every state with u = 0 from the next one on (~/stop, deactivate)."""
        self.queue().zero = True
        self.phase = phase
        self.stale_episode = False

    def active_or_refusal(self) -> str:
        """Return '' while active, else why ~/start and ~/stop are refused."""
        if self.phase in ('unconfigured', 'inactive', 'finalized'):
            return f'not active ({self.phase}): activate the node first'
        return ''

    # ---------------------------------------------------------------- live changes
    def set_eta(self, eta: float) -> None:
        """Eta in force from the next state (the pending design, if any, takes it too)."""
        if self.active is None:
            return
        change = self.queue()
        change.maneuver = (change.maneuver or self.active).with_eta(eta)
        if self.pending is not None:
            self.pending = self.pending.with_eta(eta)
        self.log('info', f'eta = {eta:g} in force from the next state')

    def set_pending(self, changes: Mapping[str, Any], maneuver: Maneuver) -> None:
        """Keep an accepted design change: it applies at the next restart (~/start, activate)."""
        self.pending_changes.update(changes)
        self.pending = maneuver
        text = ', '.join(f'{k}={v}' for k, v in self.pending_changes.items())
        self.log('info', f'design change accepted ({text}): {maneuver.describe()}; '
                         'applies at the next ~/start')

    def set_start(self, start_ns: int) -> None:
        """Put a maneuver start in force from the next state (a resumed maneuver)."""
        if self.active is not None:
            self.queue().start_ns = start_ns

    def queue(self) -> Change:
        """Return the change the next state applies (created on first use)."""
        if self.change is None:
            self.change = Change()
        return self.change

    # ---------------------------------------------------------------- the loop
    def drop(self, counter: str, message: str) -> None:
        """Count a state the caller could not read (`counter`), and warn (throttled)."""
        self.counters[counter] += 1
        self.warn(counter, f'{message}; dropped')

    def from_writer(self, gid: bytes | None) -> bool:
        """
        Return whether a state of publisher `gid` is obeyed (ptstab_ros.one_writer).

        A state of a second publisher is refused (counted in ``writer.refused``, an error
        logged once per WARN_THROTTLE s) unless ``writer.allow``.
        """
        writer = self.writer
        if gid is None or writer.accept(gid):
            return True
        followed = writer.name(writer.followed) if writer.followed is not None else ''
        self.warn('writer', f'{writer.topic}: a second publisher ({writer.name(gid)}) refused;'
                            f' following {followed} '
                            '(allow_multiple_publishers:=true follows every one)',
                  level='error')
        return False

    def answer(self, stamp_ns: int, x: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """
        Answer the state x stamped `stamp_ns`: (u, status), or (u, None), or (None, None).

        (u, status): a new state, u and the status row [t, gamma_bar, V, saturated, U1..Um]
        (arrays owned by the core, rewritten by the next call). (u, None): the state is the
        last one again (same stamp and x: a lockstep plant re-sends a state whose answer it
        has not seen), u is the same answer. (None, None): dropped and counted (non-finite,
        stamp not after the last, wrong length).
        """
        c = self.counters
        if len(x) != self.n:
            self.drop('dropped_length', f'state: expected {self.n} positions, got {len(x)}')
            return None, None
        # A finite sum implies finite entries; only a non-finite sum needs the full check.
        if not math.isfinite(x.sum()) and not np.isfinite(x).all():
            c['dropped_nonfinite'] += 1
            self.warn('nonfinite', f'state: non-finite position {x.tolist()}; dropped')
            return None, None
        last = self.last_stamp_ns
        if last is not None and stamp_ns <= last:
            c['dropped_stamp'] += 1
            if stamp_ns == last and np.array_equal(x, self._last_x):
                c['reanswered'] += 1
                return self.u, None
            self.warn('stamp', f'state: stamp {stamp_ns * 1e-9:.9f} s not after the last '
                               f'accepted {last * 1e-9:.9f} s; dropped')
            return None, None
        assert self.active is not None
        sample_ns = self.active.sample_ns
        if last is not None:
            self.last_interval_ns = stamp_ns - last
        if last is not None and sample_ns and stamp_ns - last > sample_ns:
            c['slow_samples'] += 1
            self.max_interval_ns = max(self.max_interval_ns, stamp_ns - last)
        self.last_stamp_ns = stamp_ns
        if self.change is not None:
            self._apply_change(stamp_ns)
        snap = self.active
        t = maneuver_time(stamp_ns, self.start_ns)
        status = self.status
        if self.zero:
            self.u[:] = 0.0
            status[3:] = 0.0
            gamma, V = snap.status(t, x)
        else:
            u, U = snap.step(t, x)
            if not math.isfinite(u.sum()):
                c['nonfinite_inputs'] += 1
                self.warn('nonfinite_u', f'law gave non-finite u = {u.tolist()} at t = {t:g}; '
                                         'publishing u = 0', level='error')
                u = U = np.zeros(self.m)
            self.u[:] = u
            gamma, V = snap.step.status(x)   # the row of the law's t: no second table look-up
            saturated = bool((np.abs(U) > self._u_max).any())
            c['saturated_steps'] += saturated
            status[3] = saturated
            status[4:] = U
            self.phase = 'running' if t < snap.design.T_c else 'frozen'
        status[0] = t
        status[1], status[2] = gamma, V
        self._last_x = x   # not written to after this call (the caller's own buffer)
        self.last_state_wall = self.clock()
        c['states'] += 1
        c['inputs'] += 1
        if self.stale_episode:
            self.stale_episode = False
            self.log('info', 'states resumed')
        return self.u, status

    def check_stale(self, stale_timeout: float) -> bool:
        """
        Return True if the running maneuver has had no state for `stale_timeout` s (phase stale).

        The caller then publishes u = 0 (stamped now); one stale event per episode.
        """
        if self.phase not in ('running', 'frozen', 'stale'):
            return False
        if self.clock() - self.last_state_wall <= stale_timeout:
            return False
        if not self.stale_episode:
            self.stale_episode = True
            self.counters['stale_events'] += 1
            self.log('warning', f'no state for {stale_timeout:g} s: publishing u = 0')
        self.phase = 'stale'
        self.u[:] = 0.0
        return True

    def record(self, effective_from_ns: int, start_ns: int | None) -> DesignRecord:
        """Return the record of the maneuver in force from the state `effective_from_ns` on."""
        assert self.active is not None
        return self.active.record.replace(
            maneuver_start_ns=-1 if start_ns is None else start_ns,
            effective_from_ns=effective_from_ns, zero_input=self.zero)

    def _apply_change(self, stamp_ns: int) -> None:
        """Put the queued change in force from the state stamped `stamp_ns`, and say so."""
        change, self.change = self.change, None
        assert change is not None
        if change.maneuver is not None:
            resized = change.maneuver.design is not self.active.design
            self.active = change.maneuver
            if resized:
                self._bind()
        if change.zero is not None:
            self.zero = change.zero
        if change.start_ns is not KEEP:
            self.start_ns = change.start_ns
        if self.start_ns is None:
            self.start_ns = stamp_ns
            self.counters['maneuvers'] += 1
            self.log('info', f'maneuver {self.counters["maneuvers"]} starts at '
                             f'{stamp_ns * 1e-9:.9f} s: {self.active.describe()}')
        self.on_record(self.record(stamp_ns, self.start_ns))

    def _bind(self) -> None:
        """Take the sizes and input bound of the design in force (B may change m)."""
        design = self.active.design
        self.n, self.m = design.n, design.m
        self._u_max = design.system.u_max
        self.u = np.zeros(self.m)
        self.status = np.zeros(4 + self.m)


# How often the worker looks whether the node that owns it is still alive (s).
OWNER_POLL_S = 1.0


def _owner_alive(owner: int) -> bool:
    """Return whether process `owner` exists and is not a zombie (Linux: /proc)."""
    try:
        with open(f'/proc/{owner}/stat', 'rb') as f:
            return f.read().rsplit(b')', 1)[1].split()[0] != b'Z'
    except FileNotFoundError:
        return False
    except OSError:
        import os
        try:
            os.kill(owner, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return True


def _watch_owner(owner: int) -> None:
    import os
    while _owner_alive(owner):
        time.sleep(OWNER_POLL_S)
    os._exit(0)


def _worker_init(owner: int) -> None:
    import signal
    import threading
    # A Ctrl-C or SIGTERM to the process group is the node's to handle: the worker ends
    # when the node closes the pool. A node killed outright (SIGKILL) closes nothing, and the
    # worker (a child of the forkserver, which holds its own liveness pipe open through the
    # worker) would wait on its task queue forever: it watches the node and exits within
    # OWNER_POLL_S of its death, and the forkserver with it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    threading.Thread(target=_watch_owner, args=(owner,), daemon=True,
                     name='owner-watch').start()


def _ready() -> bool:
    return True


class DesignBuilder:
    """
    One worker process that runs :func:`build_design` (no GIL shared with the caller).

    A forkserver process with this module preloaded forks the worker: no DDS thread of the
    node is copied, and the worker does not re-import the numerics. ``submit(values)``
    returns a concurrent.futures.Future of (Design, Certificate); ``close()`` ends the worker
    (a build still running is abandoned: nothing of it is applied).
    """

    def __init__(self) -> None:
        self._pool: Any = None
        self._future: Any = None

    def _ensure(self) -> Any:
        if self._pool is None:
            import concurrent.futures
            import multiprocessing
            import os
            ctx = multiprocessing.get_context('forkserver')
            ctx.set_forkserver_preload(['ptstab_ros.controller_core'])
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=ctx, initializer=_worker_init,
                initargs=(os.getpid(),))
        return self._pool

    def start(self) -> None:
        """Start the worker now (it loads the numerics while the caller starts up)."""
        self._ensure().submit(_ready)

    def submit(self, values: Mapping[str, Any]) -> Any:
        from concurrent.futures.process import BrokenProcessPool
        try:
            self._future = self._ensure().submit(build_design, dict(values))
        except BrokenProcessPool:   # the worker died (killed): a new one
            self.close()
            self._future = self._ensure().submit(build_design, dict(values))
        return self._future

    def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        future, self._future = self._future, None
        if future is not None and not future.done():
            # A build still running is not waited for: its worker ends now.
            for process in list((getattr(pool, '_processes', None) or {}).values()):
                if process.is_alive():
                    process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
