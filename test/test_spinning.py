# SPDX-License-Identifier: Apache-2.0
"""
Tests of ptstab_ros.spinning in this process.

(the node processes are tested end to end in
test_robustness.py::test_signal_to_every_node_ends_the_run_cleanly).
"""

import os
import signal
import threading
import time

import pytest

# Multi-process: `make check` leaves this module out (setup.cfg markers).
pytestmark = pytest.mark.integration


@pytest.fixture
def saved_signal_handlers():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_stop_signal_is_recorded_and_wakes_without_an_exception(saved_signal_handlers, signum):
    from ptstab_ros.spinning import StopSignals
    woken = threading.Event()
    stop = StopSignals(woken.set)
    try:
        os.kill(os.getpid(), signum)           # no KeyboardInterrupt may reach this frame
        assert woken.wait(5.0), 'wake() not called'
        assert stop.received == signum
        os.kill(os.getpid(), signal.SIGINT)    # a second signal changes nothing
        time.sleep(0.05)
        assert stop.received == signum
    finally:
        stop.close()
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN


def test_only_parameter_events_handlers_are_dropped(ros):
    from ptstab_ros.spinning import drop_parameter_events_handlers
    from rclpy.event_handler import PublisherEventCallbacks
    from std_msgs.msg import String
    node = ros.node('spinning_test')
    matched = PublisherEventCallbacks(matched=lambda _info: None, use_default_callbacks=False)
    mine = node.create_publisher(String, 'mine', 10, event_callbacks=matched)
    before = list(node.waitables)
    assert len(mine.event_handlers) == 1 and mine.event_handlers[0] in before
    assert drop_parameter_events_handlers(node) == 2          # rclpy's two defaults
    after = list(node.waitables)
    assert after == mine.event_handlers                       # the node's own one is kept
    assert drop_parameter_events_handlers(node) == 0
    node.destroy_publisher(mine)                              # still destroys cleanly
