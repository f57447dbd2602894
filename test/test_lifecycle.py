# SPDX-License-Identifier: Apache-2.0
"""The managed controller: every lifecycle transition driven through its lifecycle services."""
from __future__ import annotations

import numpy as np
from peers import controller_args, expected, NS, Peer, SERVICE_TIMEOUT, STARTUP_TIMEOUT
import pytest
from rosproc import NodeProcess

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration


class Lifecycle:
    """Clients of the controller's change_state and get_state services."""

    def __init__(self, peer: Peer) -> None:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        self.peer = peer
        self.Transition, self.ChangeState, self.GetState = Transition, ChangeState, GetState
        self.change = peer.node.create_client(ChangeState, '/controller/change_state')
        self.get = peer.node.create_client(GetState, '/controller/get_state')

    def _call_read_only(self, client, request):
        """
        Return a request that changes nothing, asked again if its response is lost.

        right after a service is ready its response writer may not have matched this client yet
        (the DDS race test_readme.py also meets).
        """
        assert client.wait_for_service(timeout_sec=10.0)
        for _ in range(3):
            future = client.call_async(request)
            if self.peer.ros.spin_until(future.done, 10.0):
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f'{client.srv_name} did not answer 3 requests in 30 s')

    def state(self) -> str:
        return self._call_read_only(self.get, self.GetState.Request()).current_state.label

    def warm_up(self) -> None:
        """
        Return a transition that does not exist.

        Refused, changes nothing, matches the responses.
        """
        request = self.ChangeState.Request()
        request.transition.label = 'no_such_transition'
        assert self._call_read_only(self.change, request).success is False

    def transition(self, label: str) -> bool:
        request = self.ChangeState.Request()
        request.transition.label = label
        return self.peer.call(self.change, request).success


def wait_services(peer: Peer, lifecycle: Lifecycle, proc: NodeProcess) -> None:
    ok = peer.ros.spin_until(lambda: lifecycle.change.service_is_ready()
                             and lifecycle.get.service_is_ready()
                             and peer.set_client.service_is_ready(), STARTUP_TIMEOUT, proc)
    assert ok, proc.output()
    lifecycle.warm_up()


def input_publishers(peer: Peer) -> int:
    return peer.node.count_publishers('/input')


def test_transitions_through_the_lifecycle_services(node_env, ros, paper_design):  # noqa: F811
    d = paper_design
    x = np.array([0.2, -0.1, 0.3, -0.2])
    args = controller_args('autostart:=false', 'stale_timeout:=100.0')
    with NodeProcess('controller', args, node_env) as proc:
        peer = Peer(ros)
        lifecycle = Lifecycle(peer)
        wait_services(peer, lifecycle, proc)
        # autostart false: unconfigured, no design, no topics, the services refuse.
        assert lifecycle.state() == 'unconfigured'
        assert input_publishers(peer) == 0 and not peer.designs
        assert peer.diagnostic_values(lambda v: True)['_message'] == 'unconfigured'
        refused = peer.trigger('start')
        assert not refused.success and 'not active (unconfigured)' in refused.message

        # A design the configure transition refuses: the node stays unconfigured, with the reason.
        assert peer.set_parameter('T', 10.0).successful   # nothing to check it against yet
        assert lifecycle.transition('configure') is False
        assert lifecycle.state() == 'unconfigured'
        values = peer.diagnostic_values(lambda v: 'configure_error' in v)
        assert values['_level'] == 2
        assert ('configure failed: invalid design: T = 10 is below the certified bound'
                in values['_message'])

        assert peer.set_parameter('T', 0.0).successful
        assert lifecycle.transition('configure') is True
        assert lifecycle.state() == 'inactive'
        assert peer.ros.spin_until(lambda: peer.matched() and input_publishers(peer) == 1
                                   and peer.state_pub.get_subscription_count() == 1,
                                   SERVICE_TIMEOUT), proc.output()
        assert peer.designs[-1]['T'] == d.T
        # inactive: states are answered with u = 0, so a lockstep plant keeps going.
        u = peer.exchange(1 * NS, x)
        np.testing.assert_array_equal(u, [0.0])
        assert peer.diagnostic_values(lambda v: v['states'] == '1')['_message'] == 'inactive'

        assert lifecycle.transition('activate') is True
        assert lifecycle.state() == 'active'
        # The maneuver starts at this state.
        u, status = peer.exchange_with_status(2 * NS, x)
        np.testing.assert_allclose(u, expected(d, 0.0, x)[0], rtol=0, atol=1e-12)
        u, status = peer.exchange_with_status(3 * NS, x)
        np.testing.assert_allclose(u, expected(d, 1.0, x)[0], rtol=0, atol=1e-12)
        assert status.position[0] == pytest.approx(1.0)

        assert lifecycle.transition('deactivate') is True
        assert lifecycle.state() == 'inactive'
        u = peer.exchange(4 * NS, x)
        np.testing.assert_array_equal(u, [0.0])
        assert peer.diagnostic_values(lambda v: v['states'] == '4')['phase'] == 'inactive'
        assert not peer.trigger('stop').success

        # A design change while configured is checked at once and applies at activate.
        assert not peer.set_parameter('T', 10.0).successful
        assert peer.set_parameter('eta', 1.0).successful
        assert lifecycle.transition('activate') is True
        u = peer.exchange(5 * NS, x)
        np.testing.assert_allclose(u, expected(d, 0.0, x, eta=1.0)[0], rtol=0, atol=1e-12)

        assert lifecycle.transition('deactivate') is True
        assert lifecycle.transition('cleanup') is True
        assert lifecycle.state() == 'unconfigured'
        assert peer.ros.spin_until(lambda: input_publishers(peer) == 0, SERVICE_TIMEOUT)
        assert lifecycle.transition('activate') is False   # no such transition from here

        assert lifecycle.transition('shutdown') is True
        assert proc.wait(30) == 0, proc.output()
        assert 'shut down from unconfigured' in proc.output()
        assert 'Traceback' not in proc.output()


def test_autostart_configures_and_activates(node_env, ros):
    with NodeProcess('controller', controller_args(), node_env) as proc:
        peer = Peer(ros)
        lifecycle = Lifecycle(peer)
        wait_services(peer, lifecycle, proc)
        peer.wait_ready(proc)
        assert lifecycle.state() == 'active'
        assert lifecycle.transition('shutdown') is True
        assert proc.wait(30) == 0, proc.output()
