# SPDX-License-Identifier: Apache-2.0
"""
The test side of the controller over DDS: a peer node and the helpers around it.

:class:`Peer` publishes states and keeps every input, status, design record and diagnostics
status it receives, with readers as deep as the recorder's; :func:`write_params` and
:func:`ros_args` make a node's parameters; :func:`make_design` and :func:`expected_input` are
the offline design and law a controller's answers are held against. Test modules import these
from here, never from each other.
"""
from __future__ import annotations

import array
import json
from pathlib import Path
import time
from typing import Any, Callable, Sequence

import numpy as np
import rosproc
from rosproc import NodeProcess

NS = 1_000_000_000
# Any parameter change builds a Design (1-3 s); parameter and start-up waits allow for a
# loaded machine.
STARTUP_TIMEOUT = 60.0
SERVICE_TIMEOUT = 30.0
ANSWER_TIMEOUT = 10.0
PAPER_EXAMPLE = rosproc.REPO / 'config' / 'paper_example.yaml'
# The double integrator of the brief: T is about 10 s, so a realtime run is short.
DOUBLE_INTEGRATOR: dict[str, Any] = {
    'A': [0.0, 1.0, 0.0, 0.0], 'B': [0.0, 1.0], 'n': 2, 'u_max': 1.0, 'omega': 'ball',
    'D': 1.0, 'gamma0': 0.0, 'T': 0.0, 'T_c': 0.0, 'margin': 0.2, 'eta': 5.0,
    'schedule': 'refined', 'law': 'xie_zhou', 'x0': [0.5, -0.3]}


def write_params(path: Path, **params: Any) -> Path:
    """Return a ROS parameter file giving `params` to every node (the /** section)."""
    import yaml
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}, sort_keys=False))
    return path


def ros_args(params_file: Path | str, *overrides: str) -> list[str]:
    args = ['--ros-args', '--params-file', str(params_file)]
    for p in overrides:
        args += ['-p', p]
    return args


def controller_args(*overrides: str) -> list[str]:
    """Return the ROS arguments of the paper example (config/paper_example.yaml) plus -p's."""
    return ros_args(PAPER_EXAMPLE, *overrides)


def make_design(params: dict, **changes: Any):
    from ptstab_ros.core.design import Design
    from ptstab_ros.core.params import spec_from_params
    return Design(spec_from_params({**params, **changes}))


def expected_input(design, t: float, x, eta: float | None = None) -> np.ndarray:
    """Return the law's input at maneuver time t (ptstab_ros.core.laws.make_law)."""
    return expected(design, t, x, eta)[0]


def expected(design, t: float, x, eta: float | None = None):
    """Return make_law(design, eta)(t, x): (u, status values) of the offline law."""
    from ptstab_ros.core.laws import make_law
    return make_law(design, eta)(t, np.asarray(x, float))


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def values_of(status) -> dict:
    """Return a DiagnosticStatus as a dict of its values plus _level and _message."""
    values = {kv.key: kv.value for kv in status.values}
    level = status.level
    values['_level'] = int.from_bytes(level, 'little') if isinstance(level, bytes) else int(level)
    values['_message'] = status.message
    return values


def no_traceback(proc: NodeProcess) -> None:
    text = proc.stdout() + proc.stderr()
    assert 'Traceback' not in text, proc.output()


def wall_stamp_ns() -> int:
    """Now on the system clock, the clock of a node without use_sim_time."""
    return time.time_ns()


class Peer:
    """
    A test-side node: publishes states, collects inputs, status, design and diagnostics.

    Inputs and diagnostics are kept with their receive time (time.monotonic()). The readers
    keep what this process has not taken yet, as the recorder's do: the tests count every
    input, and a keep-last 10 reader of a test process starved on a loaded host lost 3 of 200
    inputs once in CI.
    """

    def __init__(self, ros: rosproc.RosContext, namespace: str = '', status: bool = True,
                 name: str = 'controller_peer') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from ptstab_ros.protocol import DESIGN_QOS
        from ptstab_ros.protocol import PEER_QOS as QOS
        from ptstab_ros.protocol import RECORDER_QOS as KEEP
        from rcl_interfaces.srv import GetParameters, SetParameters
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        self.ros = ros
        self.JointState = JointState
        self.node = ros.node(name, namespace=namespace)
        self.state_pub = self.node.create_publisher(JointState, 'state', QOS)
        self.inputs: list = []
        self.statuses: list = []
        self.states: list = []
        self.designs: list[dict] = []
        self.diagnostics: list[tuple[float, dict]] = []
        self.readers = [self.node.create_subscription(
            JointState, 'input', lambda m: self.inputs.append((time.monotonic(), m)), KEEP)]
        if status:
            self.readers.append(self.node.create_subscription(
                JointState, 'status', self.statuses.append, KEEP))
        self.node.create_subscription(String, 'design',
                                      lambda m: self.designs.append(json.loads(m.data)),
                                      DESIGN_QOS)
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: self.diagnostics.extend((time.monotonic(), values_of(s))
                                              for s in m.status), 10)
        prefix = (namespace.rstrip('/') + '/controller') if namespace else '/controller'
        self.set_client = self.node.create_client(SetParameters, f'{prefix}/set_parameters')
        self.get_client = self.node.create_client(GetParameters, f'{prefix}/get_parameters')
        self.start_client = self.node.create_client(Trigger, f'{prefix}/start')
        self.stop_client = self.node.create_client(Trigger, f'{prefix}/stop')
        self.SetParameters, self.GetParameters = SetParameters, GetParameters
        self.Trigger = Trigger

    def subscribe_states(self) -> None:
        """Also collect the plant's states (for closed-loop runs)."""
        from ptstab_ros.protocol import RECORDER_QOS as KEEP
        self.node.create_subscription(self.JointState, 'state', self.states.append, KEEP)

    def matched(self, design: bool = True) -> bool:
        """
        Return whether the controller's readers and writers are matched with this node's.

        Both ways: the state writer has the controller's reader, and this node's input (and
        status) readers have the controller's writers; an input written before its reader
        matched would be lost (volatile durability), so a test would wait for it in vain.
        """
        return (bool(self.designs or not design)
                and self.state_pub.get_subscription_count() > 0
                and all(r.get_publisher_count() > 0 for r in self.readers))

    def wait_ready(self, proc: NodeProcess, services: bool = True) -> None:
        clients = (self.set_client, self.start_client) if services else ()
        ok = self.ros.spin_until(
            lambda: self.matched() and all(c.service_is_ready() for c in clients),
            STARTUP_TIMEOUT, until_exit=proc)
        assert ok, 'controller not ready\n' + proc.output()

    def send(self, stamp_ns: int, x: Sequence[float]) -> None:
        msg = self.JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS)
        msg.name = [f'x{i + 1}' for i in range(len(x))]
        msg.position = array.array('d', [float(v) for v in x])
        self.state_pub.publish(msg)

    def answers(self, stamp_ns: int) -> list:
        return [m for _, m in self.inputs if stamp_of(m) == stamp_ns]

    def status_of(self, stamp_ns: int) -> list:
        return [s for s in self.statuses if stamp_of(s) == stamp_ns]

    def exchange(self, stamp_ns: int, x: Sequence[float]) -> np.ndarray:
        """Send one state and wait for the input answering it."""
        self.send(stamp_ns, x)
        ok = self.ros.spin_until(lambda: self.answers(stamp_ns), ANSWER_TIMEOUT)
        assert ok, f'no answer to the state stamped {stamp_ns} ns'
        return np.array(self.answers(stamp_ns)[-1].effort)

    def exchange_with_status(self, stamp_ns: int, x: Sequence[float]) -> tuple:
        """Send one state and wait for its input and status: (u, status message)."""
        self.send(stamp_ns, x)
        ok = self.ros.spin_until(
            lambda: self.answers(stamp_ns) and self.status_of(stamp_ns), ANSWER_TIMEOUT)
        assert ok, f'no answer to the state stamped {stamp_ns} ns'
        return np.array(self.answers(stamp_ns)[-1].effort), self.status_of(stamp_ns)[-1]

    def spin(self, seconds: float) -> None:
        self.ros.spin_until(lambda: False, seconds)

    def settle(self, seconds: float = 0.3) -> None:
        """Spin a while, for messages that should not come (or late ones) to arrive."""
        self.spin(seconds)

    def call(self, client, request):
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, SERVICE_TIMEOUT), 'service call timed out'
        return future.result()

    def set_parameter(self, name: str, value: Any):
        from rclpy.parameter import Parameter
        request = self.SetParameters.Request()
        request.parameters = [Parameter(name, value=value).to_parameter_msg()]
        return self.call(self.set_client, request).results[0]

    def get_parameter(self, name: str) -> Any:
        from rclpy.parameter import parameter_value_to_python
        request = self.GetParameters.Request(names=[name])
        value = parameter_value_to_python(self.call(self.get_client, request).values[0])
        return list(value) if isinstance(value, (array.array, np.ndarray)) else value

    def trigger(self, which: str):
        client = {'start': self.start_client, 'stop': self.stop_client}[which]
        return self.call(client, self.Trigger.Request())

    def wait_diagnostics(self, predicate: Callable[[dict], bool], timeout: float = 5.0,
                         since: float | None = None) -> tuple[float, dict]:
        """(receive time, values) of the first report after `since` (default: now) matching."""
        since = time.monotonic() if since is None else since

        def match():
            return next(((t, v) for t, v in self.diagnostics if t >= since and predicate(v)),
                        None)
        self.ros.spin_until(lambda: match() is not None, timeout)
        found = match()
        last = self.diagnostics[-1][1] if self.diagnostics else None
        assert found is not None, f'no matching diagnostics within {timeout} s; last: {last}'
        return found

    def diagnostic_values(self, predicate: Callable[[dict], bool], timeout: float = 5.0
                          ) -> dict:
        """Values of the first diagnostics report (from now on) satisfying predicate(values)."""
        return self.wait_diagnostics(predicate, timeout)[1]
