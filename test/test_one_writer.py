# SPDX-License-Identifier: Apache-2.0
"""
In-process tests of the one-writer rule (ptstab_ros.one_writer) and the lockstep start gate.

No DDS: OneWriter decides per message from the publisher's GID and the graph's (GID, node)
pairs; ControllerCore.from_writer and the /diagnostics formatter use it; StartGate
(plant_sim.start_gate) decides the first state of a lockstep plant from match counts.
"""
from __future__ import annotations

import pytest

PLANT = bytes(range(16))
ROGUE = bytes(range(1, 17))
OTHER = bytes(range(2, 18))


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def writer(allow: bool = False, silence_s: float = 0.5):
    from ptstab_ros.one_writer import OneWriter
    clock = Clock()
    return OneWriter('state', allow=allow, silence_s=silence_s, clock=clock), clock


def test_follows_the_first_publisher_and_refuses_the_others():
    w, clock = writer()
    w.update_graph([(PLANT, '/plant'), (ROGUE, '/rogue')])
    assert w.accept(PLANT) and w.followed == PLANT
    clock.now = 0.1
    assert not w.accept(ROGUE) and not w.accept(ROGUE)
    assert w.accept(PLANT)
    assert w.refused == 2
    report = w.report()
    assert report == {'topic': 'state', 'extra': ['/rogue'], 'allowed': False, 'refused': 2,
                      'followed': '/plant'}


def test_unknown_gid_is_obeyed_and_the_graph_still_names_a_second_publisher():
    w, _ = writer()
    assert w.accept(None) and w.followed is None
    w.update_graph([(PLANT, '/plant'), (ROGUE, '/rogue')])
    assert w.report()['extra'] == ['/plant', '/rogue']
    w.update_graph([(PLANT, '/plant')])
    assert w.report()['extra'] == []


def test_a_refused_writer_not_in_the_graph_is_named_by_its_gid_until_reported():
    w, _ = writer()
    assert w.accept(PLANT)
    assert not w.accept(ROGUE)
    extra = w.report()['extra']
    assert len(extra) == 1 and ROGUE.hex()[-16:] in extra[0] and 'unknown node' in extra[0]
    assert w.report()['extra'] == []   # refused since the previous report only
    assert w.refused == 1              # the count stays


def test_allow_follows_every_publisher_and_still_names_them():
    w, _ = writer(allow=True)
    w.update_graph([(PLANT, '/plant'), (ROGUE, '/rogue')])
    assert w.accept(PLANT) and w.accept(ROGUE) and w.accept(PLANT)
    assert w.refused == 0 and w.extra_messages == 1 and w.followed == PLANT
    report = w.report()
    assert report['allowed'] and report['extra'] == ['/rogue']


def test_a_silent_followed_publisher_is_let_go():
    """A restarted plant (a new publisher) is followed once the old one is silent."""
    w, clock = writer(silence_s=0.5)
    assert w.accept(PLANT)
    clock.now = 0.4
    assert not w.accept(ROGUE)
    clock.now = 0.95
    assert w.accept(ROGUE) and w.followed == ROGUE
    assert not w.accept(PLANT)


def test_a_followed_publisher_that_left_the_graph_is_let_go():
    w, _ = writer(silence_s=100.0)
    assert w.accept(PLANT)
    w.update_graph([])                  # not in the graph yet: it stays followed
    assert not w.accept(ROGUE)
    w.update_graph([(PLANT, '/plant'), (ROGUE, '/rogue')])
    w.update_graph([(ROGUE, '/rogue')])   # it was there and has left
    assert w.followed is None
    assert w.accept(ROGUE) and w.followed == ROGUE


@pytest.fixture(scope='module')
def paper():
    from conftest import PAPER_EXAMPLE
    from ptstab_ros.controller_core import build_design
    from ptstab_ros.core.params import load_params_file
    return build_design(load_params_file(str(PAPER_EXAMPLE)))


def test_controller_core_answers_only_the_followed_publisher(paper):
    import numpy as np
    from ptstab_ros.controller_core import ControllerCore, Maneuver
    from ptstab_ros.diagnostics import controller_report, ERROR, OK, WARN
    logs = []
    clock = Clock()
    core = ControllerCore(log=lambda level, msg: logs.append((level, msg)), clock=clock)
    core.configure(Maneuver.build(paper[0], 5.0, paper[1]), None)
    core.restart(None)
    core.writer.update_graph([(PLANT, '/plant'), (ROGUE, '/rogue')])
    x = np.array([0.3, -0.1, 0.2, -0.3])
    assert core.from_writer(PLANT)
    core.answer(0, x)
    assert not core.from_writer(ROGUE) and not core.from_writer(ROGUE)
    errors = [m for level, m in logs if level == 'error']
    assert len(errors) == 1, logs     # throttled: one line per WARN_THROTTLE s
    assert '/rogue' in errors[0] and 'following /plant' in errors[0]
    assert core.from_writer(None)       # no GID known (rclpy's executor): obeyed
    level, message, values = controller_report(core, dict(core.counters),
                                               publishers=core.writer.report())
    values = dict(values)
    assert level == ERROR and 'a second publisher on state: /rogue (refused' in message
    assert values['refused_messages'] == 2 and values['extra_publishers'] == '/rogue'
    assert values['followed_publisher'] == '/plant'
    core.writer.allow = True
    assert core.from_writer(ROGUE)
    level, message, _ = controller_report(core, dict(core.counters),
                                          publishers=core.writer.report())
    assert level == WARN and 'several publishers on state: /rogue' in message
    core.writer.update_graph([(PLANT, '/plant')])
    level, message, _ = controller_report(core, dict(core.counters),
                                          publishers=core.writer.report())
    assert level == OK and message == 'running'


def gate(min_subscribers: int = 1, settle_s: float = 0.5):
    from plant_sim.start_gate import StartGate
    clock = Clock()
    return StartGate(min_subscribers, settle_s, clock), clock


def test_start_gate_waits_for_every_subscription_the_graph_shows():
    g, clock = gate()
    assert not g.ready(matched=1, shown=2, controllers=1)   # the recorder is not matched yet
    assert 'more matched subscription' in g.waiting_for()
    assert not g.ready(matched=2, shown=2, controllers=1)   # matched: the settle time starts
    clock.now = 0.4
    assert not g.ready(matched=2, shown=2, controllers=1)
    assert g.waiting_for() == 'the settle time (0.5 s)'
    clock.now = 0.5
    assert g.ready(matched=2, shown=2, controllers=1)


def test_start_gate_restarts_the_settle_time_when_a_subscription_appears():
    g, clock = gate()
    assert not g.ready(1, 1, 1)
    clock.now = 0.3
    assert not g.ready(1, 2, 1)      # a recorder subscribes during the settle time
    clock.now = 0.6
    assert not g.ready(2, 2, 1)      # matched now: the settle time starts again
    clock.now = 1.05
    assert not g.ready(2, 2, 1)
    clock.now = 1.1
    assert g.ready(2, 2, 1)


def test_start_gate_restarts_the_settle_time_when_a_node_is_discovered():
    # A new plant discovers the running participants one by one: a recorder discovered after
    # the controller was matched (its subscription not in the graph yet) restarts the wait.
    g, clock = gate()
    assert not g.ready(1, 1, 1, nodes=2)
    clock.now = 0.4
    assert not g.ready(1, 1, 1, nodes=3)     # the recorder's node, its reader not yet
    clock.now = 0.85
    assert not g.ready(1, 1, 1, nodes=3)
    clock.now = 0.9
    assert g.ready(1, 1, 1, nodes=3)


def test_start_gate_needs_the_controller_and_min_subscribers():
    g, clock = gate(min_subscribers=2, settle_s=0.0)
    assert not g.ready(2, 2, 0) and 'input' in g.waiting_for()
    assert not g.ready(1, 1, 1) and 'min_subscribers 2' in g.waiting_for()
    assert g.ready(2, 1, 1)          # the graph may lag the matches


def test_start_gate_waits_for_the_readers_the_controller_reports():
    # The plant's graph lacks the running recorder (discovered later); the controller, matched
    # already, reports one reader of state besides its own: the plant waits for it.
    g, clock = gate()
    assert not g.ready(1, 1, 1, nodes=2, reported=None, reporter=True)   # report awaited
    assert 'state_readers' in g.waiting_for()
    assert not g.ready(1, 1, 1, nodes=2, reported=1, reporter=True)
    assert '1 more matched subscription' in g.waiting_for()
    clock.now = 2.7                     # the recorder's participant, discovered late
    assert not g.ready(2, 2, 1, nodes=3, reported=1, reporter=True)   # the settle time starts
    clock.now = 3.2
    assert g.ready(2, 2, 1, nodes=3, reported=1, reporter=True)
    assert not g.report_given_up


def test_start_gate_gives_up_a_reported_reader_it_never_matches():
    g, clock = gate(settle_s=0.5)
    assert not g.ready(1, 1, 1, reported=1, reporter=True)
    clock.now = 9.9
    assert not g.ready(1, 1, 1, reported=1, reporter=True)
    clock.now = 10.0                    # report_wait_s: started without it, said once
    assert not g.ready(1, 1, 1, reported=1, reporter=True) and g.report_given_up
    clock.now = 10.5
    assert g.ready(1, 1, 1, reported=1, reporter=True)


def test_start_gate_without_a_report_keeps_the_graph_rule():
    # A controller that publishes no report (another implementation): graph and settle time.
    g, clock = gate()
    assert not g.ready(1, 1, 1, reported=None, reporter=False)
    clock.now = 0.5
    assert g.ready(1, 1, 1, reported=None, reporter=False)


def test_start_gate_gives_up_a_reader_only_the_graph_shows():
    # A subscription in the graph the plant never matches (its host unreachable) holds the
    # start for report_wait_s, not for ever; min_subscribers is waited for without limit.
    g, clock = gate(min_subscribers=1, settle_s=0.0)
    assert not g.ready(1, 2, 1) and '2 in the graph' in g.waiting_for()
    assert '1 more matched subscription' in g.waiting_for()
    clock.now = 10.0
    assert g.ready(1, 2, 1) and g.report_given_up
    g, clock = gate(min_subscribers=2, settle_s=0.0)
    clock.now = 100.0
    assert not g.ready(1, 1, 1) and 'min_subscribers 2' in g.waiting_for()


def test_reaches_compares_reliability_and_durability_only():
    from ptstab_ros.graph import reaches
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy as D, QoSProfile, ReliabilityPolicy as R

    def qos(r, d, **kw):
        return QoSProfile(depth=10, reliability=r, durability=d, **kw)
    writer = qos(R.RELIABLE, D.TRANSIENT_LOCAL)
    assert reaches(writer, qos(R.RELIABLE, D.VOLATILE))
    assert reaches(writer, qos(R.BEST_EFFORT, D.TRANSIENT_LOCAL))
    assert not reaches(qos(R.RELIABLE, D.VOLATILE), qos(R.RELIABLE, D.TRANSIENT_LOCAL))
    assert not reaches(qos(R.BEST_EFFORT, D.VOLATILE), qos(R.RELIABLE, D.VOLATILE))
    # What the graph reports for a remote endpoint with default deadline and lease: rclpy's
    # qos_check_compatible calls that an error; it matches.
    remote = qos(R.RELIABLE, D.TRANSIENT_LOCAL, deadline=Duration(seconds=2147483647),
                 liveliness_lease_duration=Duration(seconds=2147483647))
    assert reaches(writer, remote)
