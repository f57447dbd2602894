# SPDX-License-Identifier: Apache-2.0
"""
One writer per topic: which publisher of a topic a node obeys (no rclpy).

The controller obeys ``state``, the plant ``input``; a second publisher there (a stray test
node, a second plant or controller, a replayed bag) would otherwise be followed message by
message. :class:`OneWriter` follows the first publisher whose message it takes and refuses
the messages of every other one (counted), unless ``allow`` is set. The followed publisher
is let go when it leaves the graph or has sent nothing for ``silence_s`` seconds, so that a
restarted plant or controller (a new publisher) is followed again.

Publishers are told apart by their GID (the DDS writer's GUID as rmw gives it): per message
from the message info (ptstab_ros.publisher_gid), in the graph from
``get_publishers_info_by_topic``. A message whose GID is unknown (None) is accepted: the
graph still reports a second publisher. This is no security boundary: a participant can
claim any GUID (docs/reliability.md, "One writer per topic").
"""
from __future__ import annotations

import time
from typing import Any, Callable, Iterable

__all__ = ['OneWriter', 'gid_text']


def gid_text(gid: bytes) -> str:
    """Return a GID as a short hex string (its last 8 bytes: the entity within a participant)."""
    return gid.hex()[-16:]


class OneWriter:
    """
    Follow one publisher of `topic`; refuse, count and name the others.

    ``accept(gid)`` decides per message; ``update_graph(publishers)`` takes the graph's
    (gid, node name) pairs; ``report()`` gives the /diagnostics view (ptstab_ros.diagnostics)
    and forgets the writers refused since the previous report.
    """

    def __init__(self, topic: str, allow: bool = False, silence_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.topic = topic
        self.allow = allow
        self.silence_s = silence_s
        self.clock = clock
        self.followed: bytes | None = None
        self.refused = 0          # messages of another publisher, not followed
        self.extra_messages = 0   # messages of another publisher, followed (allow)
        self._last = -float('inf')
        self._graph: dict[bytes, str] = {}
        self._followed_in_graph = False
        self._others: set[bytes] = set()   # writers of messages not followed, since report()

    def accept(self, gid: bytes | None) -> bool:
        """Return whether to obey the message of publisher `gid` (None: unknown, obeyed)."""
        if gid is None:
            return True
        now = self.clock()
        if gid == self.followed:
            self._last = now
            return True
        if self.followed is None or now - self._last > self.silence_s:
            self.followed, self._last = gid, now
            self._followed_in_graph = gid in self._graph
            return True
        self._others.add(gid)
        if self.allow:
            self.extra_messages += 1
            return True
        self.refused += 1
        return False

    def update_graph(self, publishers: Iterable[tuple[bytes, str]]) -> None:
        """Take the graph's publishers of the topic: (GID, node name) pairs."""
        self._graph = {bytes(gid): name for gid, name in publishers}
        if self.followed is None:
            return
        if self.followed in self._graph:
            self._followed_in_graph = True
        elif self._followed_in_graph:
            # It was in the graph and has left: the next publisher to send is followed.
            self.followed, self._followed_in_graph = None, False

    def name(self, gid: bytes) -> str:
        """Return the node of publisher `gid` as the graph shows it, or its GID."""
        return self._graph.get(gid) or f'an unknown node (gid {gid_text(gid)})'

    def extra(self) -> list[str]:
        """Return the nodes of the publishers other than the followed one (graph and messages)."""
        graph = dict(self._graph)
        if self.followed is not None:
            graph.pop(self.followed, None)
        elif len(graph) < 2:
            graph = {}
        return sorted({*graph.values(), *map(self.name, self._others)})

    def report(self) -> dict[str, Any]:
        """Return the one-writer state for /diagnostics; forget the writers refused since."""
        out = {'topic': self.topic, 'extra': self.extra(), 'allowed': self.allow,
               'refused': self.refused, 'followed': (self.name(self.followed)
                                                     if self.followed is not None else '')}
        self._others = set()
        return out
