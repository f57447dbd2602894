# SPDX-License-Identifier: Apache-2.0
"""
What the ROS graph shows of a topic's endpoints, as plain values for the ROS-free checks.

:func:`graph_publishers` gives the (GID, node) pairs of ptstab_ros.one_writer;
:func:`matchable_subscriptions` counts the subscriptions a publisher's QoS can reach, for the
plant's start gate (plant_sim.start_gate).
"""
from __future__ import annotations

from typing import Any

__all__ = ['graph_publishers', 'matchable_subscriptions', 'node_name']


def node_name(info: Any) -> str:
    """Return the full name (namespace and name) of a TopicEndpointInfo's node."""
    namespace = info.node_namespace.rstrip('/')
    return f'{namespace}/{info.node_name}'


def graph_publishers(node: Any, topic: str) -> list[tuple[bytes, str]]:
    """Return (GID, node name) of each publisher of the resolved `topic` the graph shows."""
    return [(bytes(info.endpoint_gid), node_name(info))
            for info in node.get_publishers_info_by_topic(topic)]


def matchable_subscriptions(node: Any, topic: str, qos: Any) -> int:
    """Return how many subscriptions of `topic` the graph shows that `qos` can match."""
    from rclpy.qos import qos_check_compatible, QoSCompatibility
    return sum(qos_check_compatible(qos, info.qos_profile)[0] != QoSCompatibility.ERROR
               for info in node.get_subscriptions_info_by_topic(topic))
