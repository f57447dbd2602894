# SPDX-License-Identifier: Apache-2.0
"""
How the controller meets a robot: x from a sensor_msgs/JointState, u to a command topic.

A robot running ros2_control publishes ``/joint_states`` (all its joints, position and velocity,
in any order) and takes commands on a forward command controller's ``commands`` topic
(std_msgs/Float64MultiArray, one value per joint of that controller, no stamp). The controller
parameters ``state_joints``, ``state_fields`` and ``command_topic`` select this; see
:class:`RobotInterface`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

__all__ = ['FIELDS', 'RobotInterface']

FIELDS = ('position', 'velocity', 'effort')


@dataclass(frozen=True)
class RobotInterface:
    """
    x_i = JointState.<fields[i]>[index of joints[i]]; u published on ``command_topic``.

    Empty ``joints``: the package's own ``state`` topic (x = position, in order). Empty
    ``command_topic``: no command topic, only the stamped ``input``.
    """

    joints: tuple[str, ...] = ()
    fields: tuple[str, ...] = ()
    command_topic: str = ''

    @classmethod
    def from_parameters(cls, joints: Sequence[str], fields: Sequence[str], command_topic: str,
                        n: int) -> 'RobotInterface':
        """
        Check the parameters against the state dimension n; ValueError names the problem.

        :param joints: ``state_joints``: the joint of each state component (n names, a joint
            may appear once per field), or empty.
        :param fields: ``state_fields``: position, velocity or effort per component (n), or
            empty for position everywhere.
        :param command_topic: ``command_topic``, or empty.
        :param n: the design's state dimension.
        """
        joints, fields = tuple(joints), tuple(fields)
        if not joints:
            if fields:
                raise ValueError(f'state_fields {list(fields)} needs state_joints (the joint of '
                                 'each state component)')
            return cls((), (), command_topic)
        if len(joints) != n:
            raise ValueError(f'state_joints must name n = {n} joints (one per state '
                             f'component), got {len(joints)}: {list(joints)}')
        if any(not j for j in joints):
            raise ValueError(f'state_joints: empty joint name in {list(joints)}')
        fields = fields or ('position',) * n
        if len(fields) != n:
            raise ValueError(f'state_fields must give n = {n} fields (one per state component) '
                             f'or none, got {len(fields)}: {list(fields)}')
        bad = sorted({f for f in fields if f not in FIELDS})
        if bad:
            raise ValueError(f"state_fields: {', '.join(bad)} is not one of "
                             f"{', '.join(FIELDS)}")
        pairs = list(zip(joints, fields))
        twice = sorted({f'{j}.{f}' for j, f in pairs if pairs.count((j, f)) > 1})
        if twice:
            raise ValueError(f"state_joints/state_fields: {', '.join(twice)} used twice")
        return cls(joints, fields, command_topic)
