# SPDX-License-Identifier: Apache-2.0
"""
When a lockstep plant may publish its first state (no rclpy).

A lockstep run starts once: its controller is matched (a publisher of ``input`` and a
subscription of ``state``), at least ``min_subscribers`` subscriptions of ``state`` are
matched, every subscription of ``state`` that the graph shows (and the plant's QoS can reach)
is matched, and all of that, and the number of nodes the plant has discovered, has held
unchanged for ``settle_s`` seconds. The settle time lets a recorder that is already running
show up before the first state: a new plant discovers the running participants one by one
(on a loaded host the recorder's came after the controller's was matched), and rosbag2
subscribes only once it sees the plant's publisher (polling the graph every 0.1 s); each
discovery restarts the settle time, so a lockstep run does not start without it. A recorder
started after the plant's first state gets the plant's history only (transient local,
ptstab_ros.protocol.PUB_QOS_DEPTH states); ``min_subscribers:=2`` makes the plant wait for a
recorder that is not running yet.
"""
from __future__ import annotations

import time
from typing import Callable

__all__ = ['StartGate']


class StartGate:
    """Decide the start of a lockstep run from the match counts (see the module docstring)."""

    def __init__(self, min_subscribers: int = 1, settle_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.min_subscribers = min_subscribers
        self.settle_s = settle_s
        self.clock = clock
        self._since: float | None = None
        self._counts = (0, 0, 0)
        self.last = (0, 0, 0)   # (matched, shown, controllers) of the last call

    def ready(self, matched: int, shown: int, controllers: int, nodes: int = 0) -> bool:
        """
        Return whether the first state may go out now.

        `matched`: subscriptions of ``state`` matched with the plant's publisher; `shown`:
        those the graph shows that the publisher's QoS can reach; `controllers`: publishers
        of ``input`` matched with the plant's subscription; `nodes`: the nodes discovered.
        """
        self.last = (matched, shown, controllers)
        now = self.clock()
        if controllers < 1 or matched < max(self.min_subscribers, shown):
            self._since = None
            return False
        if self._since is None or (matched, shown, nodes) != self._counts:
            self._since, self._counts = now, (matched, shown, nodes)
        return now - self._since >= self.settle_s

    def waiting_for(self) -> str:
        """Return what the start waits for, for a log line."""
        matched, shown, controllers = self.last
        if controllers < 1:
            return "a publisher of 'input' (the controller)"
        want = max(self.min_subscribers, shown)
        if matched < want:
            return (f"{want - matched} more matched subscription(s) of 'state' ({matched} "
                    f'matched, {shown} in the graph, min_subscribers {self.min_subscribers})')
        return f'the settle time ({self.settle_s:g} s)'
