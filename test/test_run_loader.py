# SPDX-License-Identifier: Apache-2.0
"""
Tests of ptstab_ros.run_loader: inputs attributed to design records by stamp, not arrival.

A recorded run (fixture two_di_dt0.02, eta = 5 throughout) is rewritten so that from state K on
its inputs are those of eta = 2, computed offline with the law of the same design (the
reference), with a record saying so logged after every input of the file: the latest arrival
the recorder can see. The check must hold by the record's stamp, and fail where a record of
version 1 (no stamp) leaves only the arrival order.
"""
from pathlib import Path

from conftest import copy_messages
import numpy as np
from ptstab_ros.check import analyze_run, RECOMPUTE_TOL
from ptstab_ros.core.laws import make_law
from ptstab_ros.mcap_reader import read_run
from ptstab_ros.mcap_writer import McapRunWriter
from ptstab_ros.protocol import cdr_stamp_ns, DesignRecord, maneuver_time
from ptstab_ros.run_loader import load_run
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

FIXTURE = Path(__file__).resolve().parent / 'data' / 'two_di_dt0.02.mcap'
K = 300
NEW_ETA = 2.0


def rewrite(dst: Path, late_record: dict, late_log_time: str) -> Path:
    """
    Return the fixture with inputs of eta = 2 from state K on and `late_record` logged late.

    `late_record` is logged at the start ('first') or after the last message ('last').
    """
    run = load_run(FIXTURE)
    log = read_run(FIXTURE)
    rec = run.last
    law = make_law(rec.design, NEW_ETA)
    x = dict(zip(run.state_ns.tolist(), run.x))
    switch = int(run.state_ns[K])
    messages = sorted((t, topic, data) for topic, msgs in log.raw.items() for t, data in msgs)
    writer = McapRunWriter(dst)
    for topic, type_name in log.types.items():
        writer.add_channel(topic, type_name)
    first = DesignRecord.from_dict(rec.record.to_dict()).replace(
        effective_from_ns=int(run.state_ns[0]), maneuver_start_ns=rec.start_ns)
    writer.add_design(first.to_dict(), messages[0][0] - 2)
    if late_log_time == 'first':
        writer.add_design(late_record, messages[0][0] - 1)
    for log_time, topic, data in messages:
        stamp = cdr_stamp_ns(data)
        if topic == '/input' and stamp >= switch and stamp in x:
            msg = deserialize_message(data, JointState)
            msg.effort = law(maneuver_time(stamp, rec.start_ns), x[stamp])[0].tolist()
            data = serialize_message(msg)
        writer.write(topic, data, log_time)
    if late_log_time == 'last':
        writer.add_design(late_record, messages[-1][0] + 1)
    writer.finish()
    return dst


@pytest.fixture(scope='module')
def records():
    run = load_run(FIXTURE)
    base = run.last.record.replace(maneuver_start_ns=run.last.start_ns)
    stamped = base.replace(eta=NEW_ETA, effective_from_ns=int(run.state_ns[K])).to_dict()
    version1 = {k: v for k, v in stamped.items()
                if k not in ('record_version', 'effective_from_ns', 'effective_from')}
    return stamped, version1


@pytest.mark.parametrize('when', ['first', 'last'])
def test_a_stamped_record_governs_from_its_stamp_whenever_it_arrived(tmp_path, records, when):
    path = rewrite(tmp_path / f'{when}.mcap', records[0], when)
    report, run = analyze_run(path)[:2]
    assert [r.eta for r in run.governing] == [5.0, NEW_ETA]
    assert run.record_for(int(run.state_ns[K - 1])).eta == 5.0
    assert run.record_for(int(run.state_ns[K])).eta == NEW_ETA
    r = report.report['recompute']
    assert r['holds'] and r['max_deviation'] <= RECOMPUTE_TOL, r
    assert r['recomputed'] == len(run.state_ns)


def test_a_version_1_record_governs_what_was_logged_after_it(tmp_path, records):
    """Logged last, it governs nothing the law computed: the eta = 2 inputs fail at eta = 5."""
    path = rewrite(tmp_path / 'v1.mcap', records[1], 'last')
    report = analyze_run(path)[0].report['recompute']
    assert not report['holds'] and report['max_deviation'] > 1e-3, report


def test_an_input_before_every_record_is_not_recomputed_and_fails(tmp_path, records):
    run = load_run(FIXTURE)
    late_first = DesignRecord.from_dict(records[0]).replace(
        eta=5.0, effective_from_ns=int(run.state_ns[1]))
    path = tmp_path / 'ungoverned.mcap'
    log = read_run(FIXTURE)
    writer = McapRunWriter(path)
    copy_messages(log, writer)
    writer.add_design(late_first.to_dict(), 0)
    writer.finish()
    report = analyze_run(path)[0].report['recompute']
    assert report['ungoverned_nonzero'] == 1 and not report['holds'], report
    assert np.isfinite(report['max_deviation'])
