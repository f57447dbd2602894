"""Spin a node until it is done or SIGINT/SIGTERM asks it to stop, with no asynchronous exception.

rclpy's own signal handling (``rclpy.init()`` with the default handler options) shuts the context
down under whatever is running and lets Python raise KeyboardInterrupt at an arbitrary bytecode of
the main thread. An interrupt that lands inside rclpy's ``Task.__init__`` leaves a half-built Task
whose ``__del__`` prints a traceback (seen once in CI, in the recorder); one that lands in a
callback has to be told apart from a real error. Here rclpy installs no handler: ours only record
the signal, the spin loop sees it within ``POLL_S`` and the node ends through its normal path
(summary, file finished) with the context still valid.
"""

from __future__ import annotations

import signal
from typing import Callable, Iterable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

__all__ = ["POLL_S", "StopSignals", "init", "spin"]

# Longest time between a signal and the end of the spin: the executor's wait (in C, where Python
# signal handlers cannot run) returns at least this often.
POLL_S = 0.1


def init(args: Iterable[str] | None = None) -> None:
    """``rclpy.init`` without rclpy's signal handlers (see the module docstring)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


class StopSignals:
    """SIGINT and SIGTERM set ``received`` (the first signal number) and nothing else."""

    def __init__(self) -> None:
        self.received: int | None = None
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handler)

    def _handler(self, signum: int, _frame: object) -> None:
        if self.received is None:
            self.received = signum


def spin(node: Node, done: Callable[[], bool] = lambda: False) -> int | None:
    """Run the node's callbacks until ``done()`` or a stop signal; return that signal or None.

    Afterwards the process is ending, and further SIGINT/SIGTERM are ignored (SIG_IGN): they can
    interrupt neither the shutdown work (finishing a file, logging the summary) nor interpreter
    finalization, where Python restores the default action for its own handlers and a late
    signal (Ctrl-C held down) would kill the process with -2 instead of its exit code.
    """
    stop = StopSignals()
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while stop.received is None and not done():
            executor.spin_once(timeout_sec=POLL_S)
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    return stop.received
