# SPDX-License-Identifier: Apache-2.0
"""
Two hosts: controller and plant in two network namespaces joined by a veth pair.

Topology (created and removed by the test, root only): namespace A holds the controller and
a small diagnostics/state reader, namespace B the plant; veth A 10.213.0.1/24 <-> veth B
10.213.0.2/24; no other interface and no route out, so DDS traffic stays between the two.

Discovery: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET works with Fast DDS in Jazzy over the veth
(multicast discovery on the veth, no multicast route needed; found by trying). LOCALHOST
would not cross it. The veth byte counters show the user data goes over UDP between the
namespaces, not through shared memory: cutting the link stops the loop.

The loop runs in lockstep, so what it computes does not depend on the host's speed: every
state the reader gets is compared with the in-process sampled simulation (core.simulate at the
same dt). A realtime 500 Hz loop of this design needs every answer within its period near T
(at 100 Hz the sampled loop itself ends at 7e-2 ||x(0)||); on a loaded 2-core host it missed
that (CI, once: 1.7e-2 ||x(0)||), which says nothing about the network. The realtime loop and
its faults are tested on one host (test_robustness.py, section 4).
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time
from typing import Iterator

import numpy as np
from peers import DOUBLE_INTEGRATOR, make_design, NS, ros_args, write_params
from ptstab_ros.core.simulate import simulate
import pytest
import rosproc
from rosproc import NodeProcess

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration

STARTUP_TIMEOUT = 60.0
ADDRESSES = ('10.213.0.1/24', '10.213.0.2/24')

# Runs inside namespace A: prints one JSON line per diagnostics status, design record and
# state stamped at a multiple of argv[1] ns (every 10th sample, T among them), so the test (in
# the root namespace) can read them. The state reader keeps every sample it has not taken yet
# (the recorder's depth): a keep-last 10 reader starved on a loaded host lost the samples
# before T once, and the test had none within 0.1 s of T.
READER = r"""
import json, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt32

def out(**kv):
    print(json.dumps(kv), flush=True)

def on_diag(msg):
    for s in msg.status:
        v = {kv.key: kv.value for kv in s.values}
        level = int.from_bytes(s.level, 'little') if isinstance(s.level, bytes) else s.level
        out(kind='diag', time=time.time(), level=int(level), message=s.message, **v)

every_ns = int(sys.argv[1])
def on_state(msg):
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    if stamp % every_ns == 0:
        out(kind='state', time=time.time(), stamp=stamp, x=list(msg.position))

rclpy.init()
node = Node('ns_reader')
reliable = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=10000)
latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
node.create_subscription(JointState, 'state', on_state, reliable)
node.create_subscription(String, 'design', lambda m: out(kind='design', **json.loads(m.data)),
                         latched)
node.create_subscription(UInt32, 'state_readers', lambda m: out(kind='readers', count=m.data),
                         latched)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


def _ip(*args: str) -> None:
    subprocess.run(['ip', *args], check=True, capture_output=True, text=True, timeout=10)


class Namespaces:
    """Two network namespaces joined by a veth pair; removed again by close()."""

    def __init__(self) -> None:
        tag = str(os.getpid() % 100000)
        self.names = (f'pts_a{tag}', f'pts_b{tag}')
        self.veths = (f'ptsva{tag}', f'ptsvb{tag}')
        self.created: list[str] = []

    def create(self) -> None:
        for ns in self.names:
            _ip('netns', 'add', ns)
            self.created.append(ns)
        _ip('link', 'add', self.veths[0], 'netns', self.names[0], 'type', 'veth',
            'peer', 'name', self.veths[1], 'netns', self.names[1])
        for ns, veth, address in zip(self.names, self.veths, ADDRESSES):
            _ip('-n', ns, 'addr', 'add', address, 'dev', veth)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'link', 'set', veth, 'up')
        # DDS picks its interfaces when a participant is created: wait for the veth to carry.
        deadline = time.monotonic() + 10.0
        while not all(self._operstate(i) == 'UP' for i in (0, 1)):
            assert time.monotonic() < deadline, 'the veth pair did not come up'
            time.sleep(0.05)

    def _operstate(self, which: int) -> str:
        path = f'/sys/class/net/{self.veths[which]}/operstate'
        return subprocess.run(self.exec_prefix(which) + ['cat', path], capture_output=True,
                              text=True, timeout=10).stdout.strip().upper()

    def exec_prefix(self, which: int) -> list[str]:
        return ['ip', 'netns', 'exec', self.names[which]]

    def link(self, up: bool) -> None:
        _ip('-n', self.names[1], 'link', 'set', self.veths[1], 'up' if up else 'down')

    def rx_bytes(self) -> int:
        text = subprocess.run(['ip', '-n', self.names[0], '-s', 'link', 'show', self.veths[0]],
                              capture_output=True, text=True, timeout=10).stdout.splitlines()
        rx = next(i for i, line in enumerate(text) if line.strip().startswith('RX:'))
        return int(text[rx + 1].split()[0])

    def close(self) -> None:
        # Deleting a namespace removes its end of the veth and with it the pair.
        for ns in self.created:
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, timeout=10)
        self.created = []


@pytest.fixture
def namespaces() -> Iterator[Namespaces]:
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root')
    if shutil.which('ip') is None:
        pytest.skip('no ip (iproute2) command')
    probe = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f'ip netns unavailable: {probe.stderr.strip()}')
    ns = Namespaces()
    try:
        try:
            ns.create()
        except subprocess.CalledProcessError as exc:
            pytest.skip(f'cannot create namespaces/veth: {exc.stderr.strip()}')
        yield ns
    finally:
        ns.close()


class Lines:
    """The JSON lines a process printed so far, parsed incrementally."""

    def __init__(self, proc: NodeProcess) -> None:
        self.proc = proc
        self.items: list[dict] = []
        self._seen = 0

    def update(self) -> list[dict]:
        text = self.proc.stdout()
        complete = text[:text.rfind('\n') + 1].splitlines()
        for line in complete[self._seen:]:
            if line.startswith('{'):
                self.items.append(json.loads(line))
        self._seen = len(complete)
        return self.items

    def wait(self, predicate, timeout: float, what: str) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            found = next((d for d in self.update() if predicate(d)), None)
            if found is not None:
                return found
            if time.monotonic() > deadline:
                raise AssertionError(f'{what}: not seen within {timeout} s\n'
                                     + self.proc.output()[-3000:])
            time.sleep(0.1)

    def of(self, kind: str) -> list[dict]:
        return [d for d in self.update() if d['kind'] == kind]


def test_controller_and_plant_on_two_hosts_converge_and_survive_a_link_cut(namespaces,
                                                                           domain_id, tmp_path):
    dt = 0.002
    design = make_design(DOUBLE_INTEGRATOR)
    x0 = np.array(DOUBLE_INTEGRATOR['x0'])
    # Reference (independent of ROS and the network): the sampled loop in-process.
    sim = simulate(design, x0, dt=dt, t_end=design.T)
    params = write_params(tmp_path / 'di.yaml', **{**DOUBLE_INTEGRATOR, 'dt': dt,
                                                   'mode': 'lockstep', 'stop_time': 0.0})
    env = rosproc.child_env(domain_id, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                                        'ROS_LOG_DIR': str(tmp_path / 'log')})
    ns = namespaces
    controller_cmd = ns.exec_prefix(0) + rosproc.resolve_executable('controller', env)
    plant_cmd = ns.exec_prefix(1) + rosproc.resolve_executable('plant', env)
    reader_cmd = ns.exec_prefix(0) + [sys.executable, '-c', READER, str(10 * round(dt * NS))]
    with NodeProcess(reader_cmd, [], env) as reader_proc, \
            NodeProcess(controller_cmd, ros_args(params), env) as controller, \
            contextlib.ExitStack() as plant_stack:
        reader = Lines(reader_proc)
        # Every state from t = 0: the plant starts once the controller reports the reader of
        # state (the lockstep plant waits for the readers the controller reports); started
        # with the others, it could begin before the controller saw the reader (once: the
        # reader's first state came after T).
        reader.wait(lambda d: d['kind'] == 'readers' and d['count'] >= 1, STARTUP_TIMEOUT,
                    "the controller's report of the reader of state")
        plant = plant_stack.enter_context(NodeProcess(plant_cmd, ros_args(params), env))
        rx_start = ns.rx_bytes()
        try:
            started = reader.wait(lambda d: d['kind'] == 'design' and d['maneuver_start'] >= 0,
                                  STARTUP_TIMEOUT, 'maneuver start')
        except AssertionError as exc:
            raise AssertionError(f'{exc}\nplant:\n{plant.output()}\ncontroller:\n'
                                 f'{controller.output()}') from None
        start_ns = round(started['maneuver_start'] * NS)
        assert start_ns == 0, started  # lockstep: the maneuver starts at x_0, t = 0
        # The loop's state at every stamp the reader got up to T, against the reference.
        reader.wait(lambda d: d['kind'] == 'state' and d['stamp'] >= design.T * NS,
                    STARTUP_TIMEOUT + 10 * design.T, 'a state after T')
        dt_ns = round(dt * NS)
        got = [(d['stamp'] // dt_ns, np.array(d['x'])) for d in reader.of('state')
               if d['stamp'] <= design.T * NS]
        assert got, 'the reader got no state before T'
        error = max(np.linalg.norm(x - sim.x[k]) for k, x in got) / np.linalg.norm(x0)
        k_last, x_last = got[-1]
        ratio = np.linalg.norm(x_last) / np.linalg.norm(x0)
        rx = ns.rx_bytes() - rx_start

        # Cut the link for 1 s: the controller goes stale, the loop comes back.
        # The controller's diagnostics (every DIAGNOSTICS_PERIOD of steady time): a fast
        # lockstep run reaches T before the first one is read.
        reader.wait(lambda d: d['kind'] == 'diag' and 'stale_events' in d, STARTUP_TIMEOUT,
                    'a diagnostics status of the controller')
        stale_before = max(int(d['stale_events']) for d in reader.of('diag')
                           if 'stale_events' in d)
        cut = time.time()
        ns.link(up=False)
        time.sleep(1.0)
        ns.link(up=True)
        restored = time.time()
        stale = reader.wait(lambda d: d['kind'] == 'diag' and 'stale_events' in d
                            and int(d['stale_events']) > stale_before, 10.0, 'stale event')
        back = reader.wait(lambda d: d['kind'] == 'diag' and 'stale_events' in d
                           and d['time'] > restored + 0.5
                           and d['phase'] in ('running', 'frozen')
                           and int(d['states']) > int(stale['states']) + 100,
                           20.0, 'the loop back after the cut')
        states_after = [d for d in reader.of('state') if d['time'] > restored]
        stale_reports = [d for d in reader.of('diag') if cut < d['time'] < back['time']
                         and d.get('phase') == 'stale']
        for proc in (plant, controller, reader_proc):
            assert proc.returncode is None, proc.output()
        print(f'\ntwo hosts (SUBNET discovery over veth, lockstep, {rx / 1e6:.1f} MB received '
              f'by namespace A until T): {len(got)} states read up to T differ from the '
              f'in-process sampled loop by <= {error:.1e} ||x(0)||; ||x({k_last * dt:g})|| = '
              f'{ratio:.1e} ||x(0)|| (reference at T: '
              f'{sim.metrics["x_norm_T_rel"]:.1e}); link cut 1 s: stale_events '
              f'{stale_before} -> {stale["stale_events"]}, {len(stale_reports)} STALE reports, '
              f'loop back {back["time"] - restored:.1f} s after the link ({back["phase"]}), '
              f'{len(states_after)} reader samples after it')
        assert rx > 100_000, 'no user data crossed the veth'
        assert error <= 1e-9, error
        assert k_last * dt >= design.T - 0.1, k_last  # the reader has states up to T
        assert ratio <= 1e-6, ratio
        assert stale['time'] - cut < 1.0 + 1.5, 'stale reported too late'
        assert states_after, 'no states after the link came back'


def test_namespaces_are_removed(namespaces):
    """Test the fixture's own clean-up, checked from a second instance."""
    names = namespaces.names
    namespaces.close()
    listed = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert not any(n in listed for n in names), listed
    assert not Path(f'/run/netns/{names[0]}').exists()
