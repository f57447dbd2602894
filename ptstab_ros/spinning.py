# SPDX-License-Identifier: Apache-2.0
"""
Spin a node until it is done or SIGINT/SIGTERM asks it to stop, with no asynchronous exception.

rclpy's own signal handling (``rclpy.init()`` with the default handler options) shuts the context
down under whatever is running and lets Python raise KeyboardInterrupt at an arbitrary bytecode of
the main thread. An interrupt that lands inside rclpy's ``Task.__init__`` leaves a half-built Task
whose ``__del__`` prints a traceback (seen once in CI, in the recorder); one that lands in a
callback has to be told apart from a real error. Here rclpy installs no handler. Ours only record
the signal; Python's C-level handler also writes it to a wakeup pipe, and a watcher thread that
blocks on that pipe wakes the wait (C code, where no Python handler can run). The spin loop
then ends and the node finishes through its normal path (summary, file finished) with the
context still valid. The wait has no timeout, as in ``rclpy.spin``: rclpy's executor would
create an rcl timer for one at every wait, a cost on the lockstep hot path.

The wait itself is :class:`Dispatcher`'s. rclpy 7.1's executor builds a new wait set in Python
at every wake-up (an ExitStack entry, a handle and a readiness scan for each of a node's
services, timers and event handlers: 14 services and 2 timers on the controller) and wraps each
callback in a Task. A node's traffic is its subscriptions (and a realtime plant's timer), so
the dispatcher keeps one wait set of all the node's entities, runs ready subscriptions and
timers itself, and hands anything else that is ready (a service request, a QoS event) to
rclpy's executor, which runs it as ``spin_once`` would.

:func:`serve_until` lets a callback wait for work done elsewhere (a design built in a worker
process) while the node's subscriptions and timers keep running: the controller keeps
answering states while its parameter service waits for the verdict on a design change.

``PTSTAB_EXECUTOR=rclpy`` in the environment runs the nodes on rclpy's own
SingleThreadedExecutor instead of the Dispatcher (no rclpy internals used: a fallback if a
future rclpy changes them). Its cost: a new wait set per wake-up (the ping-pong round trip,
bench/bench_pingpong.py), and :func:`serve_until` blocks (the loop waits for a build).
"""

from __future__ import annotations

from contextlib import ExitStack
import faulthandler
import operator
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, NoReturn
import weakref

import rclpy
from rclpy.exceptions import InvalidHandle
from rclpy.executors import (ConditionReachedException, ExternalShutdownException,
                             ShutdownException, SingleThreadedExecutor, TimeoutException)
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

__all__ = ['create_subscription_with_gid', 'Dispatcher', 'EXECUTORS', 'executor_choice',
           'exit_within',
           'StopSignals', 'drop_parameter_events_handlers', 'init', 'serve_until', 'spin']

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXECUTOR_ENV = 'PTSTAB_EXECUTOR'
EXECUTORS = ('dispatcher', 'rclpy')
# Subscriptions whose messages the Dispatcher takes with the publisher's GID, and their
# (GidTaker, callback(data, gid)) (create_subscription_with_gid).
_WITH_GID: 'weakref.WeakKeyDictionary[Subscription, tuple[Any, Callable[..., None]]]' = \
    weakref.WeakKeyDictionary()
# The Dispatcher spinning each node (serve_until uses it) and its stop test.
_SPINNING: dict[int, tuple['Dispatcher', Callable[[], bool]]] = {}


# Once a node's main has decided to end, the process ends within this many seconds even if
# its clean-up hangs (destroying the node, the design worker, rclpy's shutdown, atexit).
EXIT_GRACE_S = 10.0
_exit_armed = threading.Event()


def _flush_console() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


def exit_within(code: int, grace_s: float = EXIT_GRACE_S) -> None:
    """
    End the process with `code` after `grace_s` s unless it has ended by then.

    Called where a main knows its exit code, before its clean-up: the one line it printed and
    its code stand even if the clean-up hangs (once in CI a controller that had printed its
    start-up error did not exit within 60 s; not reproduced in 60 runs). If it fires, the
    threads' tracebacks go to ``$ROS_LOG_DIR/ptstab_exit_<pid>.txt`` (nothing on the console).
    """
    if _exit_armed.is_set():
        return
    _exit_armed.set()

    def fire() -> None:
        time.sleep(grace_s)
        log_dir = os.environ.get('ROS_LOG_DIR')
        if log_dir:
            try:
                with open(os.path.join(log_dir, f'ptstab_exit_{os.getpid()}.txt'), 'w') as f:
                    faulthandler.dump_traceback(f, all_threads=True)
            except OSError:
                pass
        _flush_console()
        os._exit(code)
    threading.Thread(target=fire, daemon=True, name='exit-watchdog').start()


def refused_start_up(code: int = 2) -> NoReturn:
    """
    End a node that refused to start (its one line printed, its own resources released).

    Nothing of the process is worth a clean-up that could hang: ``os._exit`` after flushing
    the console, without rclpy's shutdown and the interpreter's and DDS's tear-down at exit,
    where a Python watchdog cannot run (twice in CI a controller that had printed its start-up
    error was still running 60 s later, and :func:`exit_within` had not fired).
    """
    _flush_console()
    os._exit(code)


def executor_choice(value: str | None = None) -> str:
    """Return 'dispatcher' or 'rclpy' from `value` or PTSTAB_EXECUTOR (default dispatcher)."""
    choice = (value if value is not None else os.environ.get(EXECUTOR_ENV, '')) or 'dispatcher'
    if choice not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV} must be one of {", ".join(EXECUTORS)}, got {choice!r}')
    return choice


def init(args: Iterable[str] | None = None) -> None:
    """``rclpy.init`` without rclpy's signal handlers (see the module docstring)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


class StopSignals:
    """
    SIGINT and SIGTERM set ``received`` (the first signal number) and call ``wake``.

    Must be created in the main thread (Python delivers signals there). ``close()`` sets both
    signals to SIG_IGN: the process is ending, and a late signal may interrupt neither the
    shutdown work (finishing a file, logging the summary) nor interpreter finalization, where
    Python restores the default action for its own handlers and a late signal (Ctrl-C held down)
    would kill the process with -2 instead of its exit code.
    """

    def __init__(self, wake: Callable[[], None]) -> None:
        self.received: int | None = None
        self._wake = wake
        self._read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)       # required by signal.set_wakeup_fd
        self._write_fd = write_fd
        self._previous_wakeup_fd = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        for signum in STOP_SIGNALS:
            signal.signal(signum, self._handler)
        self._watcher = threading.Thread(target=self._watch, name='stop-signals', daemon=True)
        self._watcher.start()

    def _handler(self, signum: int, _frame: object) -> None:
        self._record(signum)

    def _record(self, signum: int) -> None:
        if self.received is None and signum in STOP_SIGNALS:
            self.received = signum
        if self.received is not None:
            self._wake()

    def _watch(self) -> None:
        while True:
            try:
                data = os.read(self._read_fd, 64)
            except OSError:
                return
            if not data:                       # close(): write end closed
                return
            for signum in data:
                self._record(signum)

    def close(self) -> None:
        for signum in STOP_SIGNALS:
            signal.signal(signum, signal.SIG_IGN)
        signal.set_wakeup_fd(self._previous_wakeup_fd)
        os.close(self._write_fd)
        self._watcher.join(timeout=1.0)
        os.close(self._read_fd)


def drop_parameter_events_handlers(node: Node) -> int:
    """
    Take the QoS-event handlers of rclpy's /parameter_events publisher out of the wait set.

    rclpy gives that publisher its two default handlers (they log an incompatible QoS or type),
    and every executor wake-up walks each in Python. Its peers are rclpy and ros2cli with
    their fixed QoS. The nodes' own publishers are made with only the handlers they use.
    Returns how many were dropped.
    """
    dropped = 0
    for publisher in node.publishers:
        if publisher.topic_name != '/parameter_events':
            continue
        handlers, publisher.event_handlers = publisher.event_handlers, []
        for handler in handlers:
            node.remove_waitable(handler)
            handler.destroy()
            dropped += 1
    return dropped


class Dispatcher:
    """
    Wait on all of a node's entities; run subscriptions and timers here, the rest through rclpy.

    The wait set is built once and kept while the node has the same entities (checked by
    identity after every callback run here; a service or event callback, run by rclpy's
    executor, always lets it go: a lifecycle transition creates and destroys entities). The
    node's handles are held while it is kept (rclpy defers their destruction). Callbacks must
    be plain functions (not coroutines). ``wake()`` ends a wait from any thread.
    """

    _KINDS = ('subscription', 'guard_condition', 'timer', 'client', 'service', 'event')

    def __init__(self, node: Node, executor: SingleThreadedExecutor) -> None:
        self._node = node
        self._executor = executor
        self._guard = GuardCondition(None, None, context=node.context)
        self._held: ExitStack | None = None
        self._entities: tuple[Any, ...] = ()
        self._wait_set: Any = None
        self._adders: list[tuple[Callable[[Any], None], Any]] = []
        self._subscriptions: list[tuple[int, Subscription]] = []
        self._timers: list[tuple[int, Any]] = []
        self._waitables: list[Any] = []
        node.context.on_shutdown(self.wake)

    def wake(self) -> None:
        """End the current (or the next) wait (nothing once destroyed)."""
        try:
            self._guard.trigger()
        except InvalidHandle:
            pass

    def _current(self) -> tuple[Any, ...]:
        node = self._node
        return (*node.subscriptions, *node.timers, *node.clients, *node.services, *node.guards,
                *node.waitables)

    def _unchanged(self) -> bool:
        now = self._current()
        return len(now) == len(self._entities) and all(map(operator.is_, now, self._entities))

    def _build(self) -> None:
        node = self._node
        held = ExitStack()
        counts = dict.fromkeys(self._KINDS, 0)
        adders: list[tuple[Callable[[Any], None], Any]] = []

        def hold(kind: str, handle: Any) -> bool:
            try:
                held.enter_context(handle)
            except InvalidHandle:      # destroyed: not waited on
                return False
            adders.append((kind, handle))
            counts[kind] += 1
            return True

        subscriptions = [(sub.handle.pointer, sub) for sub in node.subscriptions
                         if hold('subscription', sub.handle)]
        timers = [(tmr.handle.pointer, tmr) for tmr in node.timers if hold('timer', tmr.handle)]
        for kind, entities in (('client', node.clients), ('service', node.services),
                               ('guard_condition', node.guards)):
            for entity in entities:
                hold(kind, entity.handle)
        hold('guard_condition', self._guard.handle)
        waitables = []
        for waitable in node.waitables:
            try:
                held.enter_context(waitable)
            except InvalidHandle:
                continue
            waitables.append(waitable)
            number = waitable.get_num_entities()
            for kind, count in zip(self._KINDS, (
                    number.num_subscriptions, number.num_guard_conditions, number.num_timers,
                    number.num_clients, number.num_services, number.num_events)):
                counts[kind] += count
        held.enter_context(node.context.handle)
        wait_set = _rclpy.WaitSet(*(counts[kind] for kind in self._KINDS), node.context.handle)
        self._adders = [(getattr(wait_set, f'add_{kind}'), handle) for kind, handle in adders]
        self._entities = self._current()
        self._subscriptions, self._timers, self._waitables = subscriptions, timers, waitables
        self._wait_set = wait_set
        self._held = held

    def release(self) -> None:
        """Let go of the wait set and the node's handles (rebuilt at the next wait)."""
        held, self._held = self._held, None
        self._wait_set = None
        self._entities = ()
        self._adders, self._subscriptions, self._timers, self._waitables = [], [], [], []
        if held is not None:
            held.close()

    def spin_once(self, done: Callable[[], bool] = lambda: False) -> None:
        """Wait for work and run what is ready: subscriptions and timers until `done()`."""
        if self._held is None:
            self._build()
        wait_set = self._wait_set
        wait_set.clear_entities()
        for add, handle in self._adders:
            add(handle)
        for waitable in self._waitables:
            waitable.add_to_wait_set(wait_set)
        wait_set.wait(-1)
        if not self._node.context.ok():
            return
        subs = wait_set.get_ready_entities('subscription')
        timers = wait_set.get_ready_entities('timer')
        guards = wait_set.get_ready_entities('guard_condition')
        # Anything else ready (a service request, a client's response, an event, a guard of
        # the node's) goes to rclpy's executor, which finds it again in its own wait.
        others = (len(guards) > (self._guard.handle.pointer in guards)
                  or wait_set.get_ready_entities('service')
                  or wait_set.get_ready_entities('client')
                  or any(waitable.is_ready(wait_set) for waitable in self._waitables))
        # After each callback: if it made or destroyed an entity, the rest of this wake-up is
        # left to the next wait (still ready there), on a wait set of the node as it is now.
        ran = 0
        for pointer, tmr in self._timers:
            if pointer in timers and tmr.handle.is_timer_ready():
                tmr.handle.call_timer()
                tmr.callback()
                ran += 1
                if done() or self._released_if_changed():
                    return
        for pointer, sub in self._subscriptions:
            if pointer in subs:
                ran += 1
                _run_subscription(sub)
                if done() or self._released_if_changed():
                    return
        if others or ran < len(subs) + len(timers):   # or a waitable's own entities
            self.release()
            self.drain(done)

    def _released_if_changed(self) -> bool:
        if self._unchanged():
            return False
        self.release()
        return True

    def drain(self, done: Callable[[], bool] = lambda: False) -> None:
        """Run, through rclpy's executor, every callback that is ready now (no waiting)."""
        executor = self._executor
        while not done():
            try:
                handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=0)
            except (TimeoutException, ShutdownException, ConditionReachedException):
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            handler.result()

    def destroy(self) -> None:
        """Release the wait set and destroy the wake guard."""
        self.release()
        self._guard.destroy()

    def serve_until(self, future: Any, stopping: Callable[[], bool]) -> bool:
        """
        Run the node's subscriptions and timers (nothing else) until `future` is done.

        For a callback that waits (a service, run through rclpy's executor): the node's
        services and events wait for it. False if `stopping()` or the context ended first.
        """
        node = self._node
        done = GuardCondition(None, None, context=node.context)

        def trigger(_future: Any) -> None:
            try:
                done.trigger()
            except InvalidHandle:
                pass
        future.add_done_callback(trigger)
        try:
            with ExitStack() as held:
                subs, timers = [], []
                for sub in node.subscriptions:
                    if _hold(held, sub.handle):
                        subs.append((sub.handle.pointer, sub))
                for tmr in node.timers:
                    if _hold(held, tmr.handle):
                        timers.append((tmr.handle.pointer, tmr))
                guards = [g.handle for g in (done, self._guard) if _hold(held, g.handle)]
                held.enter_context(node.context.handle)
                wait_set = _rclpy.WaitSet(len(subs), len(guards), len(timers), 0, 0, 0,
                                          node.context.handle)
                while not future.done():
                    if stopping() or not node.context.ok():
                        return False
                    wait_set.clear_entities()
                    for _, sub in subs:
                        wait_set.add_subscription(sub.handle)
                    for guard in guards:
                        wait_set.add_guard_condition(guard)
                    for _, tmr in timers:
                        wait_set.add_timer(tmr.handle)
                    wait_set.wait(-1)
                    if not node.context.ok():
                        return False
                    ready_timers = wait_set.get_ready_entities('timer')
                    for pointer, tmr in timers:
                        if pointer in ready_timers and tmr.handle.is_timer_ready():
                            tmr.handle.call_timer()
                            tmr.callback()
                    ready = wait_set.get_ready_entities('subscription')
                    for pointer, sub in subs:
                        if pointer in ready:
                            _run_subscription(sub)
        finally:
            done.destroy()
        return True


def _hold(held: ExitStack, handle: Any) -> bool:
    try:
        held.enter_context(handle)
    except InvalidHandle:      # destroyed: not waited on
        return False
    return True


def _run_subscription(sub: Subscription) -> None:
    with_gid = _WITH_GID.get(sub)
    if with_gid is not None:
        taken = with_gid[0].take()
        if taken is not None:
            with_gid[1](*taken)
        return
    taken = sub.handle.take_message(sub.msg_type, sub.raw)
    if taken is not None:
        if sub._callback_type is Subscription.CallbackType.MessageOnly:
            sub.callback(taken[0])
        else:
            sub.callback(*taken)


def create_subscription_with_gid(node: Node, msg_type: Any, topic: str,
                                 callback: Callable[[bytes, bytes | None], None], qos: Any,
                                 **kwargs: Any) -> Subscription:
    """
    Create a raw subscription whose callback gets (CDR bytes, publisher GID or None).

    The Dispatcher takes its messages with their publisher's GID (ptstab_ros.publisher_gid);
    rclpy's executor (``PTSTAB_EXECUTOR=rclpy``), whose message info has no GID in rclpy 7.1,
    passes None.
    """
    sub = node.create_subscription(msg_type, topic, lambda data: callback(data, None), qos,
                                   raw=True, **kwargs)
    from ptstab_ros.publisher_gid import taker
    gid_taker = taker(sub)
    if gid_taker is not None:
        _WITH_GID[sub] = (gid_taker, callback)
    return sub


def serve_until(node: Node, future: Any) -> bool:
    """
    Wait for a concurrent.futures.Future while the node keeps answering its subscriptions.

    Through the Dispatcher spinning `node` (:meth:`Dispatcher.serve_until`); with rclpy's
    executor, or before the node spins, this only blocks until the future is done. False if
    a stop signal or the end of the context came first (the future is left running).
    """
    spinning = _SPINNING.get(id(node))
    if spinning is None:
        try:
            future.result()
        except BaseException:   # noqa: B902  (the caller reads the future's outcome)
            pass
        return True
    dispatcher, stopping = spinning
    return dispatcher.serve_until(future, stopping)


def spin(node: Node, done: Callable[[], bool] = lambda: False,
         executor_kind: str | None = None) -> int | None:
    """
    Run the node's callbacks until ``done()`` or a stop signal; return that signal or None.

    ``done`` is checked after every callback. Afterwards SIGINT and SIGTERM are ignored (see
    :class:`StopSignals`). An external shutdown of the context ends the loop too.
    `executor_kind`: 'dispatcher' or 'rclpy' (default: :func:`executor_choice`).
    """
    kind = executor_choice(executor_kind)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    if kind == 'rclpy':
        stop = StopSignals(executor.wake)
        try:
            while stop.received is None and not done() and node.context.ok():
                executor.spin_once()
        except ExternalShutdownException:
            pass
        finally:
            stop.close()
            executor.remove_node(node)
            executor.shutdown(timeout_sec=0)
        return stop.received
    dispatcher = Dispatcher(node, executor)
    stop = StopSignals(dispatcher.wake)
    _SPINNING[id(node)] = (dispatcher, lambda: stop.received is not None)
    try:
        while stop.received is None and not done() and node.context.ok():
            dispatcher.spin_once(done)
    except ExternalShutdownException:
        pass
    finally:
        _SPINNING.pop(id(node), None)
        stop.close()
        dispatcher.destroy()
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    return stop.received
