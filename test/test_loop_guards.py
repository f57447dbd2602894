# SPDX-License-Identifier: Apache-2.0
"""
The loop's guards over DDS: one writer per topic, and no lockstep start before the recorder.

Plant, controller and recorder run as processes on the two double integrators (dt = 2 ms).
- Mid-run, a rogue node of this process publishes ``state`` (x = [0.9, 0, 0, 0], stamped
  after the plant's last state) and another one ``input`` (u = [1, -1] stamped as the
  plant's current state): the controller answers only the plant, the plant takes input only
  from the controller, the recorder records only them, both nodes report the rogue on
  /diagnostics (ERROR naming its node), and ``ptstab check`` passes on the recording.
- A recorder running before the plant starts (no min_subscribers) has every state of the
  run: the plant's first state waits until it has matched the readers of ``state`` the
  controller reports (plant_sim.start_gate).
"""
from __future__ import annotations

import array
from pathlib import Path

from loop_runs import (plant_summary, SCENARIO, set_plant_stop_time, start_loop,
                       wait_for_recorder)
from peers import STARTUP_TIMEOUT, values_of
import pytest
from rosproc import NodeProcess

pytestmark = pytest.mark.integration

NS = 1_000_000_000
DT_NS = 2_000_000
RUN_TIMEOUT = 300.0
ROGUE_PERIOD = 0.005
CONTROLLER, PLANT = 'ptstab_ros/controller', 'ptstab_ros/plant'


class Rogues:
    """Two nodes of this process: one publishes `state`, one `input`, while `active`."""

    def __init__(self, ros) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from ptstab_ros.protocol import DESIGN_QOS, PUB_QOS, RECORDER_QOS
        from sensor_msgs.msg import JointState
        from std_msgs.msg import UInt32
        self.JointState = JointState
        self.clock_ns = -1
        self.readers: list[int] = []   # the controller's count of the readers of state
        self.active = False
        self.state_pub = self.input_pub = None
        self.sent = 0
        self.errors: dict[str, list[str]] = {}   # diagnostic name -> its ERROR messages
        watcher = ros.node('rogue_watcher')
        # The plant's time from its states: a reader of state, which the controller reports and
        # the lockstep plant waits for, so this process is discovered before the run starts.
        watcher.create_subscription(JointState, 'state', self._on_state, RECORDER_QOS)
        watcher.create_subscription(UInt32, 'state_readers',
                                    lambda m: self.readers.append(m.data), DESIGN_QOS)
        watcher.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        # Reliable and transient local, as the plant and the controller publish: the recorder
        # (whose subscription takes transient local when every publisher offers it) gets it too.
        self.qos = PUB_QOS
        self.state_node = ros.node('rogue_state')
        self.input_node = ros.node('rogue_input')
        self.state_node.create_timer(ROGUE_PERIOD, self._publish)

    def start(self) -> None:
        """Enter the graph with the two publishers and publish from now on."""
        self.errors = {}
        self.state_pub = self.state_node.create_publisher(self.JointState, 'state', self.qos)
        self.input_pub = self.input_node.create_publisher(self.JointState, 'input', self.qos)
        self.active = True

    def _on_state(self, msg) -> None:
        stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        if stamp % DT_NS == 0:   # the plant's (k dt), not this process's rogue (+ dt/2)
            self.clock_ns = max(self.clock_ns, stamp)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            values = values_of(status)
            if self.active and values['_level'] == 2:
                self.errors.setdefault(status.name, []).append(status.message)

    def named(self, diagnostic: str, text: str) -> bool:
        """Return whether an ERROR of `diagnostic` since start() has `text`."""
        return any(text in message for message in self.errors.get(diagnostic, []))

    def reported(self) -> bool:
        return (self.named(CONTROLLER, 'a second publisher on state: /rogue_state (refused')
                and self.named(PLANT, 'a second publisher on input: /rogue_input (refused'))

    def _message(self, stamp_ns: int, field: str, values: list[float]):
        msg = self.JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS)
        msg.name = [f'x{i + 1}' for i in range(len(values))]
        setattr(msg, field, array.array('d', values))
        return msg

    def _publish(self) -> None:
        if not self.active or self.clock_ns < 0:
            return
        # A state newer than the plant's last, and an input for the plant's current state.
        self.state_pub.publish(self._message(self.clock_ns + DT_NS // 2, 'position',
                                             [0.9, 0.0, 0.0, 0.0]))
        self.input_pub.publish(self._message(self.clock_ns, 'effort', [1.0, -1.0]))
        self.sent += 1

    def stop(self) -> None:
        """Stop publishing and leave the graph (the recorder ends when `state` has none)."""
        self.active = False
        self.state_node.destroy_publisher(self.state_pub)
        self.input_node.destroy_publisher(self.input_pub)


def check(path: Path, states: int) -> dict:
    from ptstab_ros.check import analyze_run
    report = analyze_run(path)[0].report
    assert report['all_hold'], report
    assert report['samples']['states'] == states, report['samples']
    assert report['recompute']['recomputed'] == states, report['recompute']
    assert report['convergence']['t0'] == 0.0, report['convergence']
    assert 'late_start' not in report, report['late_start']
    return report


def test_rogue_publishers_of_state_and_input_are_refused(node_env, ros, tmp_path):
    # At most 30 s of simulated time (4 to 9 s of wall time here): long enough for both
    # nodes' 1-Hz diagnostics to name the rogue during the run. Once both have, the plant
    # stops 1 s of simulated time later (after the rogues left): the recording ends with a
    # stretch of the loop without them.
    stop_time = 30.0
    rogues = Rogues(ros)
    recorder, controller, plant = start_loop(node_env, tmp_path, stop_time)
    with recorder, controller:
        wait_for_recorder(ros, recorder)
        # The controller sees both readers of state (recorder, this process's watcher).
        assert ros.spin_until(lambda: rogues.readers and rogues.readers[-1] >= 2,
                              STARTUP_TIMEOUT, until_exit=controller), controller.output()
        with plant:
            assert ros.spin_until(lambda: rogues.clock_ns >= NS // 2, STARTUP_TIMEOUT,
                                  until_exit=plant), plant.output()
            rogues.start()
            # Until both nodes reported the rogue, or 2 s of simulated time before the end.
            ros.spin_until(lambda: rogues.reported()
                           or rogues.clock_ns >= (stop_time - 2.0) * NS, RUN_TIMEOUT,
                           until_exit=plant)
            rogues.stop()
            if rogues.reported():
                set_plant_stop_time(ros, min(rogues.clock_ns / NS + 1.0, stop_time), plant)
            assert plant.wait(RUN_TIMEOUT) == 0, plant.output()
            plant_log = plant.stdout() + plant.stderr()
            end = float(plant_summary(plant_log)['t'])
        assert recorder.wait(30) == 0, recorder.output()
        controller_log = controller.stdout() + controller.stderr()
        recorder_log = recorder.stderr()
    print(f'\nrogues sent {rogues.sent} states and inputs; /diagnostics ERRORs: {rogues.errors}')
    assert rogues.sent > 0
    assert rogues.reported(), rogues.errors
    # The log line comes with the first refused message, often before the graph names it.
    assert 'state: a second publisher (' in controller_log, controller_log
    assert 'refused=0 ' not in plant_log and 'input: a second publisher (' in plant_log, \
        plant_log
    assert 'not recorded (another publisher)' in recorder_log, recorder_log
    # Every state of the plant's run, from t = 0 to its last (summary line), is recorded.
    assert 0 < end <= stop_time, end
    check(tmp_path / 'run.mcap', round(end * NS / DT_NS) + 1)


def test_lockstep_start_with_a_running_recorder_records_every_state(node_env, ros, tmp_path):
    """
    The recorder runs before the plant starts; the plant has min_subscribers 1 (the default).

    A new plant discovers the running participants one by one (one came 2.7 s after another
    beside a full test run), so its graph may lack the recorder when the controller is
    matched. The controller reports on ``state_readers`` the readers of ``state`` it sees
    besides its own (here the recorder's), and the plant waits for as many
    (plant_sim.start_gate, unit-tested in test_one_writer.py): every state from t = 0 is in
    the file. Run 10 times in a row beside the helper work of this machine: 10 of 10.
    """
    from std_msgs.msg import UInt32
    from ptstab_ros.protocol import DESIGN_QOS
    stop_time = 3.0   # 1500 states: more than the plant's transient-local history keeps
    common = ['--ros-args', '--params-file', str(SCENARIO)]
    recorder = NodeProcess('recorder', common + ['-p', f'output:={tmp_path / "run.mcap"}'],
                           env=node_env)
    controller = NodeProcess('controller', common, env=node_env)
    plant = NodeProcess('plant', common + ['-p', f'stop_time:={stop_time}'], env=node_env)
    watcher = ros.node('start_watcher')
    reported: list[int] = []
    watcher.create_subscription(UInt32, 'state_readers', lambda m: reported.append(m.data),
                                DESIGN_QOS)
    with recorder, controller:
        # Running: the controller sees the recorder's reader of state.
        assert ros.spin_until(lambda: reported and reported[-1] >= 1, STARTUP_TIMEOUT,
                              until_exit=controller), controller.output()
        with plant:
            assert plant.wait(RUN_TIMEOUT) == 0, plant.output()
            # The plant waited for the reader the controller reported (it says so if it
            # gave up waiting: not here).
            assert 'starting without the rest' not in plant.output(), plant.output()
        assert recorder.wait(30) == 0, recorder.output()
    states = round(stop_time * NS / DT_NS) + 1
    check(tmp_path / 'run.mcap', states)
