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


def test_dispatcher_runs_callbacks_and_follows_the_nodes_entities(ros, domain_id):
    """
    Subscriptions, timers and a service run; entities made or destroyed by any callback count.

    The dispatcher keeps its wait set while the node's entities stay the same, so each case
    here would fail on a kept wait set: a subscription created by a service (never waited on),
    a timer that destroys itself (runs again: its handle is held) and a subscription that
    destroys itself in its own callback (gets the later messages).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from ptstab_ros.spinning import Dispatcher
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node('dispatched', context=context)
    got: dict = {'a': [], 'b': [], 'c': [], 'ticks': 0, 'ticks2': 0}
    node.create_subscription(String, 'disp_a', lambda m: got['a'].append(m.data), 100)

    def on_add(_request, response):
        node.create_subscription(String, 'disp_b', lambda m: got['b'].append(m.data), 10)
        response.success = True
        return response

    def on_c(msg):
        got['c'].append(msg.data)
        node.destroy_subscription(sub_c)

    def tick():
        got['ticks'] += 1
        if got['ticks'] == 3:
            node.destroy_timer(first)
            node.create_timer(0.01, tick2)

    def tick2():
        got['ticks2'] += 1

    node.create_service(Trigger, 'disp_add', on_add)
    sub_c = node.create_subscription(String, 'disp_c', on_c, 10)
    first = node.create_timer(0.01, tick)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    dispatcher = Dispatcher(node, executor)
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            dispatcher.spin_once(stop.is_set)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        peer = ros.node('dispatch_peer')
        pubs = {k: peer.create_publisher(String, f'disp_{k}', 100) for k in 'abc'}
        client = peer.create_client(Trigger, 'disp_add')
        assert ros.spin_until(lambda: pubs['a'].get_subscription_count() == 1
                              and pubs['c'].get_subscription_count() == 1
                              and client.service_is_ready(), 20.0)
        for k in range(50):
            pubs['a'].publish(String(data=str(k)))
        assert ros.spin_until(lambda: len(got['a']) == 50, 10.0), got['a']
        assert got['a'] == [str(k) for k in range(50)]
        future = client.call_async(Trigger.Request())
        assert ros.spin_until(future.done, 10.0) and future.result().success
        assert ros.spin_until(lambda: pubs['b'].get_subscription_count() == 1, 20.0)
        for k in range(5):
            pubs['b'].publish(String(data=str(k)))
        assert ros.spin_until(lambda: len(got['b']) == 5, 10.0), got['b']
        pubs['c'].publish(String(data='first'))
        assert ros.spin_until(lambda: got['c'], 10.0)
        for _ in range(3):
            pubs['c'].publish(String(data='after'))
        assert ros.spin_until(lambda: got['ticks2'] >= 5, 10.0), got
        ros.spin_until(lambda: False, 0.3)
        assert got['c'] == ['first']           # destroyed in its own callback: nothing after
        assert got['ticks'] == 3               # destroyed by itself: never again
    finally:
        stop.set()
        dispatcher.wake()
        thread.join(5.0)
        alive = thread.is_alive()
        if not alive:
            dispatcher.destroy()
            executor.shutdown()
            node.destroy_node()
        context.try_shutdown()
    assert not alive, 'wake() did not end the wait'


@pytest.mark.parametrize('hang', [True, False], ids=['hung_cleanup', 'clean_exit'])
def test_exit_within_ends_a_hung_exit_with_its_code(tmp_path, hang):
    # A main that armed its exit code and then hangs in its clean-up ends with that code after
    # the grace time, quietly, with the threads' tracebacks in ROS_LOG_DIR; one that exits in
    # time keeps its own code.
    import subprocess
    import sys
    code = ('import sys, time\nfrom ptstab_ros import spinning\n'
            'spinning.exit_within(3, grace_s=0.5)\n'
            + ('time.sleep(60)\n' if hang else 'sys.exit(4)\n'))
    began = time.monotonic()
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=30, env=dict(os.environ, ROS_LOG_DIR=str(tmp_path)))
    assert result.returncode == (3 if hang else 4), result.stderr
    assert result.stderr == ''
    assert time.monotonic() - began < 20
    reports = list(tmp_path.glob('ptstab_exit_*.txt'))
    assert len(reports) == (1 if hang else 0)
    if hang:   # the main thread's frame where it hung: the sleep on line 4
        assert 'File "<string>", line 4 in <module>' in reports[0].read_text()


def test_refused_start_up_exits_at_once_past_any_clean_up():
    # A refused start-up ends with its code and its printed line, at once: neither a thread
    # that never ends (a normal exit waits for it: a hang) nor an atexit hook runs.
    import subprocess
    import sys
    code = ('import atexit, sys, threading, time\nfrom ptstab_ros import spinning\n'
            'threading.Thread(target=time.sleep, args=(60,)).start()\n'
            "atexit.register(lambda: print('atexit ran'))\n"
            "print('controller: invalid design: the reason', file=sys.stderr)\n"
            'spinning.refused_start_up()\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 2, result.stderr
    assert result.stderr == 'controller: invalid design: the reason\n'
    assert result.stdout == ''
