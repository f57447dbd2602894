# SPDX-License-Identifier: Apache-2.0
"""
When a lockstep plant may publish its first state (no rclpy).

A lockstep run starts once: its controller is matched (a publisher of ``input`` and a
subscription of ``state``), at least ``min_subscribers`` subscriptions of ``state`` are
matched, every subscription of ``state`` that the graph shows (and the plant's QoS can reach)
is matched, as many as the controller reports on ``state_readers`` are matched, and all of
that, and the number of nodes the plant has discovered, has held unchanged for ``settle_s``
seconds.

The controller's report is what makes a running recorder certain: a new plant discovers the
running participants one by one, and on a loaded 2-core host one of them came up to 2.7 s
after another (measured, 20 starts beside a full test run), so the graph the plant sees can
lack the recorder for longer than any settle time. The controller, matched before the plant
starts, has long discovered the recorder: it publishes (transient local) how many
subscriptions of ``state`` other than its own it sees, and the plant waits until it has
matched that many besides the controller's. A controller that publishes no report (another
implementation) leaves the graph and the settle time. A reader that only the graph or the
report shows and that the plant does not match within ``report_wait_s`` (10 s: gone, or
unreachable from the plant's host) is given up with a warning; the controller and
``min_subscribers`` are waited for without limit. ``min_subscribers:=2`` makes the plant
wait for a recorder that is not running yet.
"""
from __future__ import annotations

import time
from typing import Callable

__all__ = ['StartGate']


class StartGate:
    """Decide the start of a lockstep run from the match counts (see the module docstring)."""

    def __init__(self, min_subscribers: int = 1, settle_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic, report_wait_s: float = 10.0
                 ) -> None:
        self.min_subscribers = min_subscribers
        self.settle_s = settle_s
        self.report_wait_s = report_wait_s
        self.clock = clock
        self._since: float | None = None
        self._counts: tuple[int, ...] = ()
        self._short_since: float | None = None   # since when only the report is unmet
        self.report_given_up = False
        self.last: tuple[int, int, int, int | None] = (0, 0, 0, None)

    def ready(self, matched: int, shown: int, controllers: int, nodes: int = 0,
              reported: int | None = None, reporter: bool = False) -> bool:
        """
        Return whether the first state may go out now.

        `matched`: subscriptions of ``state`` matched with the plant's publisher; `shown`:
        those the graph shows that the publisher's QoS can reach; `controllers`: publishers
        of ``input`` matched with the plant's subscription; `nodes`: the nodes discovered;
        `reported`: the subscriptions of ``state`` besides its own that the controller
        reports (None: no report received); `reporter`: a publisher of the report is matched
        (its transient-local report is then awaited).

        The controller and ``min_subscribers`` are waited for as long as it takes; the readers
        only the graph or the report shows, for ``report_wait_s`` at most (then
        ``report_given_up``), so that an endpoint that never matches cannot hold the run.
        """
        self.last = (matched, shown, controllers, reported)
        now = self.clock()
        if controllers < 1 or matched < self.min_subscribers:
            self._since = self._short_since = None
            return False
        wanted = max(shown, 1 + (reported or 0))
        short = (reporter and reported is None) or matched < wanted
        if short and not self.report_given_up:
            if self._short_since is None:
                self._short_since = now
            if now - self._short_since < self.report_wait_s:
                self._since = None
                return False
            self.report_given_up = True
        counts = (matched, shown, nodes, -1 if reported is None else reported)
        if self._since is None or counts != self._counts:
            self._since, self._counts = now, counts
        return now - self._since >= self.settle_s

    def waiting_for(self) -> str:
        """Return what the start waits for, for a log line."""
        matched, shown, controllers, reported = self.last
        if controllers < 1:
            return "a publisher of 'input' (the controller)"
        if matched < self.min_subscribers:
            return (f"{self.min_subscribers - matched} more matched subscription(s) of 'state' "
                    f'({matched} matched, min_subscribers {self.min_subscribers})')
        if not self.report_given_up:
            if matched < shown:
                return (f"{shown - matched} more matched subscription(s) of 'state' ({matched}"
                        f' matched, {shown} in the graph)')
            if reported is None and self._since is None:
                return "the controller's count of the readers of 'state' (state_readers)"
            if reported is not None and matched < 1 + reported:
                return (f"{1 + reported - matched} more matched subscription(s) of 'state' "
                        f'that the controller sees ({reported} besides its own, {matched} '
                        'matched)')
        return f'the settle time ({self.settle_s:g} s)'
