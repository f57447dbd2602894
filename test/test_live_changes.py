# SPDX-License-Identifier: Apache-2.0
"""
Live parameter changes during a lockstep run: the recording says which record governs which input.

Plant, controller and recorder run as processes on the 14-s scenario (two double integrators)
at dt = 4 ms (250 Hz), run until the last maneuver is 1 s past its T. While the loop runs, a
parameter client of this process changes eta at 20 random simulated times, sets
maneuver_start twice, calls ~/start twice and changes D with a ~/start once, each concurrently
with the loop (the controller answers states between the requests). Then `ptstab check` must
hold on the recording (every input recomputed from the record that governs its stamp) and
`ptstab replay` must reproduce every input within 1e-12.
The same through the official ros2cli (`ros2 param set`, `ros2 service call`) where it is
installed. A copy of the run whose records are stamped one state late must fail the check: the
attribution is by stamp.
"""
from __future__ import annotations

from pathlib import Path
import random

from loop_runs import start_loop, wait_for_recorder
import numpy as np
import pytest
import rosproc
from rosproc import NodeProcess

# Both scenarios on one worker, one after the other (make test's xdist groups): each is a
# lockstep loop running flat out while this process serves a parameter client (or ros2cli
# runs), and the two at once beside the other workers starved a recorder of a 2-core host.
pytestmark = pytest.mark.xdist_group('test_live_changes')

NS = 1_000_000_000
# 4 ms, not the scenario's 2 ms: what is checked (which record governs which input, check and
# replay exact) does not depend on the rate, and half the steps cross DDS, the recorder, the
# replay and the recompute. Not 5 ms: there the loop frozen at T_c is unstable for eta near 5
# (largest |eigenvalue| of the ZOH loop 1.38); at 4 ms at most 0.914 for every eta in [0, 5]
# and both D (0.957 at 2 ms).
DT_NS = 4_000_000
DT = DT_NS / NS
# The plan's span in simulated time: eta changes until STOP_TIME - 1, restarts and the D change
# before RESTARTS_BEFORE. The plant stops once the last maneuver has passed its T (13 s for
# D = 1, 12 s for D = 0.9) by a second: in lockstep the loop runs on while a request is served
# (the D change's design takes 1-3 s of wall time, several seconds simulated).
STOP_TIME = 20.0
RESTARTS_BEFORE = 6.0
LAST_T = 13.0
ETA_CHANGES = 20
STARTUP_TIMEOUT = 60.0
RUN_TIMEOUT = 300.0
SEED = 11


def events(rng: random.Random) -> list[tuple[float, str, float]]:
    """
    Return (simulated time, kind, value), sorted.

    Restarts requested before RESTARTS_BEFORE, eta changes until STOP_TIME - 1 (simulated s).
    """
    out = [(rng.uniform(0.2, STOP_TIME - 1.0), 'eta', round(rng.uniform(0.0, 5.0), 6))
           for _ in range(ETA_CHANGES)]
    out += [(rng.uniform(1.0, RESTARTS_BEFORE), 'maneuver_start', rng.uniform(0.0, 0.05))
            for _ in range(2)]
    out += [(rng.uniform(1.0, RESTARTS_BEFORE), 'start', 0.0) for _ in range(2)]
    out.append((rng.uniform(1.0, RESTARTS_BEFORE), 'D', 0.9))
    return sorted(out)


class Client:
    """The external parameter client: /clock in, the controller's parameter and services."""

    def __init__(self, ros) -> None:
        from ptstab_ros.protocol import DESIGN_QOS, PEER_QOS
        from rcl_interfaces.srv import SetParameters
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        self.ros = ros
        self.node = ros.node('live_parameter_client')
        self.now = -1.0
        self.records = 0
        self.node.create_subscription(Clock, '/clock', self._on_clock, PEER_QOS)
        self.node.create_subscription(String, '/design', self._on_record, DESIGN_QOS)
        self.set_clients = {node: self.node.create_client(SetParameters, f'/{node}/set_parameters')
                            for node in ('controller', 'plant')}
        self.set_client = self.set_clients['controller']
        self.start_client = self.node.create_client(Trigger, '/controller/start')
        self.SetParameters, self.Trigger = SetParameters, Trigger

    def _on_clock(self, msg) -> None:
        self.now = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_record(self, _msg) -> None:
        self.records += 1

    def in_force(self, records: int, plant: NodeProcess) -> None:
        """Until the controller has published the record after `records` (a state came)."""
        assert self.ros.spin_until(lambda: self.records > records, 30.0, until_exit=plant), \
            'no design record after the request'

    def ready(self) -> bool:
        return self.set_client.service_is_ready() and self.start_client.service_is_ready()

    def call(self, client, request) -> object:
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, 30.0), 'service call timed out'
        return future.result()

    # noqa A003: set is the verb (set a parameter), not the builtin.
    def set(self, name: str, value: float, node: str = 'controller') -> None:  # noqa: A003
        from rclpy.parameter import Parameter
        request = self.SetParameters.Request()
        request.parameters = [Parameter(name, value=float(value)).to_parameter_msg()]
        client = self.set_clients[node]
        assert client.wait_for_service(timeout_sec=30.0), f'no /{node}/set_parameters'
        result = self.call(client, request).results[0]
        assert result.successful, result.reason

    def start(self) -> None:
        response = self.call(self.start_client, self.Trigger.Request())
        assert response.success, response.message


def check_and_replay(path: Path, domain_id: int) -> tuple[dict, dict, object]:
    from ptstab_ros.check import analyze_run
    from ptstab_ros.replay import replay
    result, run, _, _ = analyze_run(path)
    replayed = replay(path, {}, timeout=120.0, domain_id=domain_id)
    return result.report, replayed, run


def print_result(report: dict, replayed: dict, run) -> None:
    print(f'{len(run.governing)} governing records; check max |du| = '
          f"{report['recompute']['max_deviation']:.3g}; replay max difference "
          f"{replayed['max_difference']:.3g} over {replayed['compared']} inputs "
          f"({replayed['steps_per_s']:.0f} steps/s, start-up {replayed['startup_s']:.1f} s)")


def assert_exact(report: dict, replayed: dict, run) -> None:
    from ptstab_ros.check import RECOMPUTE_TOL
    from ptstab_ros.replay import IDENTICAL_TOL
    r = report['recompute']
    assert report['all_hold'], report
    assert r['max_deviation'] <= RECOMPUTE_TOL, r
    assert r['recomputed'] == report['samples']['states'], r
    assert r['unpaired_nonzero'] == r['ungoverned_nonzero'] == 0, r
    assert replayed['compared'] == replayed['states'] == len(run.state_ns), replayed
    assert replayed['max_difference'] <= IDENTICAL_TOL, replayed


def test_random_live_changes_keep_check_and_replay_exact(node_env, ros, domain_id, tmp_path):
    plan = events(random.Random(SEED))
    client = Client(ros)
    recorder, controller, plant = start_loop(node_env, tmp_path, 3600.0, DT)
    done = []
    restarted = 0.0   # simulated time by which the last maneuver had started
    with recorder, controller:
        wait_for_recorder(ros, recorder)
        assert ros.spin_until(client.ready, STARTUP_TIMEOUT, until_exit=controller), \
            controller.output()
        with plant:
            for when, kind, value in plan:
                assert ros.spin_until(lambda: client.now >= when, RUN_TIMEOUT,
                                      until_exit=plant), f'{kind} at {when}: ' + plant.output()
                assert plant.returncode is None, f'the run ended before {kind} at {when} s'
                records = client.records
                if kind == 'eta':
                    client.set('eta', value)
                elif kind == 'maneuver_start':
                    client.set('maneuver_start', max(client.now - value, 0.0))
                elif kind == 'start':
                    client.start()
                else:
                    client.set('D', value)
                    client.start()
                # One request per record: the next request waits for a state in between.
                client.in_force(records, plant)
                if kind != 'eta':
                    restarted = client.now
                done.append((client.now, kind, value))
            client.set('stop_time', max(client.now, restarted + LAST_T) + 1.0, node='plant')
            assert plant.wait(RUN_TIMEOUT) == 0, plant.output()
        assert recorder.wait(30) == 0, recorder.output()
    assert len(done) == len(plan)
    report, replayed, run = check_and_replay(tmp_path / 'run.mcap', domain_id)
    print_result(report, replayed, run)
    assert_exact(report, replayed, run)
    # Every request is in the recording as a record of its own, in the order it was made.
    etas = [rec.eta for rec in run.governing]
    it = iter(etas)
    assert all(any(e == value for e in it) for _, kind, value in plan if kind == 'eta'), etas
    assert len(run.governing) == 1 + len(plan), [r.record.to_dict() for r in run.governing]
    assert run.governing[-1].design.spec.omega.D == 0.9
    assert report['convergence']['reached_T'] and report['convergence']['holds']

    # One state late, every record misattributes the input of its first state.
    late = shifted(tmp_path / 'run.mcap', tmp_path / 'late.mcap', DT_NS)
    from ptstab_ros.check import analyze_run
    assert not analyze_run(late)[0].report['recompute']['holds']


def shifted(src: Path, dst: Path, shift_ns: int) -> Path:
    """Return a copy of a run with every design record's effective_from_ns moved by shift_ns."""
    from conftest import copy_messages
    from ptstab_ros.mcap_reader import read_run
    from ptstab_ros.mcap_writer import McapRunWriter
    from ptstab_ros.protocol import DesignRecord
    log = read_run(src)
    writer = McapRunWriter(dst)
    copy_messages(log, writer)
    for logged in log.designs:
        record = DesignRecord.from_dict(logged.design)
        if record.effective_from_ns is not None and record.effective_from_ns >= 0:
            record = record.replace(effective_from_ns=record.effective_from_ns + shift_ns)
        writer.add_design(record.to_dict(), logged.log_time_ns)
    writer.finish()
    return dst


def applied(cli: rosproc.Ros2Cli, command: list[str]):
    """
    Whether a hung `command` made its change: it is then not typed again (another record).

    A ``param set``: the controller has the value (``ros2 param get``); a hung
    ``service call`` is applied by ``rosproc.Ros2Cli.run`` itself (None here).
    """
    if command[0] == 'service':
        return None
    node, name, value = command[2:]

    def has_value() -> bool:
        return f'Double value is: {float(value)}' in cli.run(['param', 'get', node, name])[1]
    return has_value


def test_ros2_param_set_during_a_run_keeps_check_and_replay_exact(domain_id, tmp_path):
    """`ros2 param set` and `ros2 service call` of the official ros2cli, as a user types them."""
    rosproc.require_ros2_tools()
    env = rosproc.ros2_env(domain_id, {'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    # ~/start first: the maneuver it begins starts from a state of the first seconds; issued
    # after slow ros2cli calls it could begin after the first maneuver's state had decayed
    # to exactly 0 (T = 13 s, a few seconds of simulated time per wall second), which
    # `ptstab check` refuses ("nothing to stabilize"); seen once under load.
    commands = [['service', 'call', '/controller/start', 'std_srvs/srv/Trigger'],
                ['param', 'set', '/controller', 'eta', '4.0'],
                ['param', 'set', '/controller', 'eta', '1.5'],
                ['param', 'set', '/controller', 'eta', '3.25']]
    # The plant runs until the commands are done, then 1 s of simulated time more.
    recorder, controller, plant = start_loop(env, tmp_path, 3600.0, DT)
    with rosproc.Ros2Cli(env, tmp_path) as cli, rosproc.RosContext(domain_id) as ros, \
            recorder, controller:
        wait_for_recorder(ros, recorder)
        client = Client(ros)
        # The ros2cli daemon answers from its own discovery (see rosproc.Ros2Cli): wait
        # until a read through it finds the controller.
        cli.wait_until_found(['param', 'get', '/controller', 'eta'], 'Double value is')
        with plant:
            for command in commands:
                # Each change on a state of its own: the loop runs (two changes before the
                # first state are one record, as they govern the same inputs; seen once
                # when the plant started late) and has stepped since the last change.
                at = max(client.now, 0.0)
                assert ros.spin_until(lambda: client.now > at, 30.0), \
                    f'the loop does not advance before ros2 {command}'
                assert plant.returncode is None, f'the run ended before ros2 {command}'
                code, output = cli.run(command, applied(cli, command))
                if code is None:   # it hung (a lost response, rosproc.Ros2Cli) after its change
                    print(output)
                    continue
                assert code == 0 and 'Traceback' not in output, output
                assert 'successful' in output or 'success=True' in output, output
            assert ros.spin_until(lambda: client.now > 0, 10.0)
            client.set('stop_time', client.now + 1.0, node='plant')
            assert plant.wait(RUN_TIMEOUT) == 0, plant.output()
        assert recorder.wait(30) == 0, recorder.output()
    report, replayed, run = check_and_replay(tmp_path / 'run.mcap', domain_id)
    print_result(report, replayed, run)
    assert_exact(report, replayed, run)
    assert [rec.eta for rec in run.governing][-1] == 3.25
    assert len(run.governing) == 1 + len(commands), [r.record.to_dict() for r in run.governing]
    assert np.all(np.diff([rec.effective_from_ns for rec in run.governing]) > 0)
