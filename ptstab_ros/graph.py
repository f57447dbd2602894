# SPDX-License-Identifier: Apache-2.0
"""
What the ROS graph shows of a topic's endpoints, as plain values for the ROS-free checks.

:func:`graph_publishers` gives the (GID, node) pairs of ptstab_ros.one_writer;
:func:`matchable_subscriptions` counts the subscriptions a publisher's QoS can reach, for the
plant's start gate (plant_sim.start_gate).
"""
from __future__ import annotations

from typing import Any

__all__ = ['graph_publishers', 'matchable_subscriptions', 'node_name', 'reaches']


def node_name(info: Any) -> str:
    """Return the full name (namespace and name) of a TopicEndpointInfo's node."""
    namespace = info.node_namespace.rstrip('/')
    return f'{namespace}/{info.node_name}'


def graph_publishers(node: Any, topic: str) -> list[tuple[bytes, str]]:
    """Return (GID, node name) of each publisher of the resolved `topic` the graph shows."""
    return [(bytes(info.endpoint_gid), node_name(info))
            for info in node.get_publishers_info_by_topic(topic)]


def reaches(writer: Any, reader: Any) -> bool:
    """
    Return whether a writer of QoS `writer` can match a reader of QoS `reader`.

    By the two policies the run's profiles set, reliability and durability (a best-effort
    writer reaches no reliable reader, a volatile one no transient-local reader). Not
    rclpy's qos_check_compatible: the graph reports the default deadline and liveliness
    lease of a remote endpoint as a finite "infinity", which that check calls an error for
    every subscription (measured with rclpy 7.1: it counted none).
    """
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    if (writer.reliability == ReliabilityPolicy.BEST_EFFORT
            and reader.reliability == ReliabilityPolicy.RELIABLE):
        return False
    return not (writer.durability == DurabilityPolicy.VOLATILE
                and reader.durability == DurabilityPolicy.TRANSIENT_LOCAL)


def matchable_subscriptions(node: Any, topic: str, qos: Any, exclude_node: str = '') -> int:
    """
    Return how many subscriptions of `topic` the graph shows that `qos` can match.

    Those of the node named `exclude_node` (its full name) are not counted.
    """
    return sum(reaches(qos, info.qos_profile)
               for info in node.get_subscriptions_info_by_topic(topic)
               if not exclude_node or node_name(info) != exclude_node)
