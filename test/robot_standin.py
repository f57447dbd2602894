# SPDX-License-Identifier: Apache-2.0
"""
A stand-in for a ros2_control robot: two double-integrator joints and one joint nobody controls.

Publishes ``/joint_states`` (sensor_msgs/JointState: j2, wheel, j1 in that order, position and
velocity, stamped with the wall clock) every ``dt`` s and takes effort commands for (j1, j2) as
std_msgs/Float64MultiArray on ``/effort_controller/commands``, as a forward command controller
does (no stamp, the latest command held). It holds still until the first command arrives, then
integrates exactly (zero-order hold) and exits 0 after ``stop_time`` s. Tick ``drop_tick``
publishes a message without j1 (a controller must drop it).

    python test/robot_standin.py --ros-args -p dt:=0.01 -p x0:=[0.3,0.1,-0.2,0.1] ...
"""
from __future__ import annotations

import sys
import time

import numpy as np


def main() -> int:
    from plant_sim.integrator import zoh_matrices
    from ptstab_ros import spinning
    import rclpy.node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    spinning.init(sys.argv)
    node = rclpy.node.Node('robot')
    dt = node.declare_parameter('dt', 0.01).value
    x = np.array(node.declare_parameter('x0', [0.3, 0.1, -0.2, 0.1]).value, dtype=float)
    stop_time = node.declare_parameter('stop_time', 9.0).value
    drop_tick = node.declare_parameter('drop_tick', 50).value
    # x = (j1 position, j1 velocity, j2 position, j2 velocity), u = (j1 effort, j2 effort)
    A = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]], dtype=float)
    B = np.array([[0, 0], [1, 0], [0, 0], [0, 1]], dtype=float)
    Ad, Bd = zoh_matrices(A, B, dt)
    u = np.zeros(2)
    counts = {'commands': 0, 'malformed': 0, 'ticks': 0}
    started: list[float] = []

    def on_command(msg: Float64MultiArray) -> None:
        if len(msg.data) != 2:
            counts['malformed'] += 1
            return
        u[:] = msg.data
        counts['commands'] += 1
        if not started:
            started.append(time.monotonic())

    node.create_subscription(Float64MultiArray, '/effort_controller/commands', on_command, 10)
    pub = node.create_publisher(JointState, '/joint_states', 10)
    wheel = [0.0]

    def tick() -> None:
        nonlocal x
        if started:
            x = Ad @ x + Bd @ u
            counts['ticks'] += 1
        wheel[0] += 0.05
        msg = JointState()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.name = ['j2', 'wheel', 'j1']
        msg.position = [x[2], wheel[0], x[0]]
        msg.velocity = [x[3], 1.0, x[1]]
        if counts['ticks'] == drop_tick:
            msg.name, msg.position, msg.velocity = ['j2', 'wheel'], [x[2], wheel[0]], [x[3], 1.0]
        pub.publish(msg)

    node.create_timer(dt, tick)
    spinning.spin(node, lambda: bool(started) and time.monotonic() - started[0] >= stop_time)
    node.get_logger().info(f"robot summary: commands={counts['commands']} ticks={counts['ticks']} "
                           f"malformed={counts['malformed']} x={x.tolist()}")
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
