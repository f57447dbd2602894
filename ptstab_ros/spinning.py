# SPDX-License-Identifier: Apache-2.0
"""
Spin a node until it is done or SIGINT/SIGTERM asks it to stop, with no asynchronous exception.

rclpy's own signal handling (``rclpy.init()`` with the default handler options) shuts the context
down under whatever is running and lets Python raise KeyboardInterrupt at an arbitrary bytecode of
the main thread. An interrupt that lands inside rclpy's ``Task.__init__`` leaves a half-built Task
whose ``__del__`` prints a traceback (seen once in CI, in the recorder); one that lands in a
callback has to be told apart from a real error. Here rclpy installs no handler. Ours only record
the signal; Python's C-level handler also writes it to a wakeup pipe, and a watcher thread that
blocks on that pipe wakes the executor's wait (C code, where no Python handler can run). The
spin loop then ends and the node finishes through its normal path (summary, file finished) with
the context still valid. The executor waits without a timeout, as ``rclpy.spin`` does: a timeout
would create an rcl timer at every wait, a cost on the lockstep hot path.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import Callable, Iterable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

__all__ = ['StopSignals', 'drop_parameter_events_handlers', 'init', 'spin']

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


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


def spin(node: Node, done: Callable[[], bool] = lambda: False) -> int | None:
    """
    Run the node's callbacks until ``done()`` or a stop signal; return that signal or None.

    ``done`` is checked after every callback. Afterwards SIGINT and SIGTERM are ignored (see
    :class:`StopSignals`).
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    stop = StopSignals(executor.wake)
    try:
        while stop.received is None and not done():
            executor.spin_once()
    finally:
        stop.close()
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    return stop.received
