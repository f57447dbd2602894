# SPDX-License-Identifier: Apache-2.0
"""
Closed-loop runs for the tests: the certified paper example offline (in-process) and over DDS.

- :func:`certified_params_file` writes the paper example with ``dt = sample_time``: the
  controller then designs for the rate (T_c, eta certified at that sample time).
- :func:`offline_run` is that loop without processes: the certified design
  (``certified_from_params``, what the controller runs at configure), the zero-order-hold
  loop of ``ptstab_ros.core.simulate`` (which the DDS loop equals sample by sample:
  test_closed_loop.py), written by the package's MCAP writer as the recorder writes a run:
  the CDR messages of ``state``, ``input``, ``status`` and ``design`` and one design record.
- :func:`record_paper_run` is the same loop over DDS: ``ptstab_ros.demo.run_demo`` (plant,
  controller and recorder processes, then ``ptstab check`` on the recording). test/conftest.py
  records it once per session (fixture ``paper_run``) for every test that reads it.
- :func:`start_loop` and :func:`wait_for_recorder`: the two double integrators' lockstep run
  (SCENARIO) with its recorder, for the live-change and loop-guard tests.
"""
from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any

import numpy as np
from rosproc import NodeProcess

REPO = Path(__file__).resolve().parent.parent
PAPER_EXAMPLE = REPO / 'config' / 'paper_example.yaml'
NS = 1_000_000_000
# The two double integrators' scenario (dt = 2 ms) of the live-change and loop-guard runs.
SCENARIO = REPO / 'config' / 'double_integrators.yaml'
RECORDER_TIMEOUT = 60.0
# The rate of the paper example's file (the demo's); the in-process loop runs it
# (test_certified_loop.py).
PAPER_DT = 0.001
# The rate of the session's shared run of the paper example over DDS: 200 Hz, a robot loop's
# rate, 13,000 lockstep steps to T + 1 s (at 1 ms: 65,000 steps and about 70 CPU-s).
SHARED_DT = 0.005


def certified_params_file(directory: Path, dt: float) -> Path:
    """Return the paper example's file with dt = sample_time = dt (T_c chosen for the rate)."""
    import yaml
    data = yaml.safe_load(PAPER_EXAMPLE.read_text())
    data['/**']['ros__parameters'].update(dt=dt, sample_time=dt)
    path = Path(directory) / f'paper_dt{dt:g}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@dataclass
class OfflineRun:
    """The certified design at one rate, its offline sampled loop and the MCAP of that loop."""

    dt: float
    design: Any
    certificate: Any
    x0: np.ndarray
    sim: Any
    mcap: Path


def certified_design(dt: float, params_file: Path | None = None):
    """(Design, Certificate, x0) of a parameter file (default: the paper example at `dt`)."""
    from ptstab_ros.core.params import certified_from_params, load_params_file, x0_from_params
    params = dict(load_params_file(str(params_file or PAPER_EXAMPLE), 'controller'))
    if params_file is None:
        params.update(dt=dt, sample_time=dt)
    design, cert = certified_from_params(params)
    return design, cert, x0_from_params(params, design.n)


def write_loop_mcap(path: Path, design, cert, sim, dt: float) -> Path:
    """
    Write the sampled loop `sim` as the recorder records a lockstep run of it.

    Each state stamped k dt is followed by its input and status (the controller's answer);
    the design record (the controller's, with its certificate) is stamped with the first
    state, which starts the maneuver, and precedes the first input, as on the wire.
    """
    from ptstab_ros.core.laws import StatusEvaluator
    from ptstab_ros.mcap_writer import McapRunWriter
    from ptstab_ros.protocol import (DesignRecord, input_names, SerializedJointState,
                                     state_names, status_names)
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    n, m = design.n, design.m
    dt_ns = round(dt * NS)
    state = SerializedJointState(state_names(n), 'position')
    command = SerializedJointState(input_names(m), 'effort')
    status = SerializedJointState(status_names(m), 'position')
    evaluate = StatusEvaluator(design)
    record = DesignRecord.of_design(design, design.spec.eta, maneuver_start_ns=0,
                                    effective_from_ns=0, certificate=cert.to_dict())
    writer = McapRunWriter(path)
    for topic, type_name in (('/state', 'sensor_msgs/msg/JointState'),
                             ('/input', 'sensor_msgs/msg/JointState'),
                             ('/status', 'sensor_msgs/msg/JointState'),
                             ('/design', 'std_msgs/msg/String')):
        writer.add_channel(topic, type_name)
    u_max = design.system.u_max
    for k in range(len(sim.t)):
        stamp = k * dt_ns
        sec, nanosec = divmod(stamp, NS)
        log = stamp + 1   # receive times after the stamps, in the loop's order
        state.values[:] = sim.x[k]
        state.set_stamp(sec, nanosec)
        writer.write('/state', state.data(), log)
        if k == 0:
            text = record.to_json()
            writer.write('/design', serialize_message(String(data=text)), log + 1)
            writer.add_design(json.loads(text), log + 1)
        command.values[:] = sim.u[k]
        command.set_stamp(sec, nanosec)
        writer.write('/input', command.data(), log + 2)
        gamma, V = evaluate(k * dt, sim.x[k])
        status.values[:3] = (k * dt, gamma, V)
        status.values[3] = float(np.any(np.abs(sim.U[k]) > u_max))
        status.values[4:] = sim.U[k]
        status.set_stamp(sec, nanosec)
        writer.write('/status', status.data(), log + 3)
    writer.finish()
    return path


def offline_run(directory: Path, dt: float) -> OfflineRun:
    """Design the paper example certified at `dt`, run its ZOH loop to T + 1 s, write its MCAP."""
    from ptstab_ros.core.simulate import simulate
    design, cert, x0 = certified_design(dt)
    sim = simulate(design, x0, dt=dt, t_end=design.T + 1.0)
    mcap = write_loop_mcap(Path(directory) / f'offline_dt{dt:g}.mcap', design, cert, sim, dt)
    return OfflineRun(dt, design, cert, x0, sim, mcap)


@dataclass
class RecordedRun:
    """A run of the demo over DDS: its folder, recording, ``ptstab check`` verdict, summary."""

    params_file: Path
    run_dir: Path
    mcap: Path
    all_hold: bool
    summary: dict


def record_paper_run(directory: Path, dt: float = SHARED_DT) -> RecordedRun:
    """Run plant, controller and recorder on the paper example certified at `dt`, lockstep."""
    from ptstab_ros.demo import run_demo
    params_file = certified_params_file(directory, dt)
    run_dir, all_hold = run_demo(Path(directory), f'dt{dt:g}', str(params_file))
    summary = json.loads((run_dir / 'summary.json').read_text())
    return RecordedRun(params_file, run_dir, run_dir / summary['files']['mcap'], all_hold,
                       summary)


def start_loop(env: dict[str, str], tmp_path: Path, stop_time: float, dt: float | None = None):
    """
    Return recorder, controller and plant processes of the SCENARIO run (not started).

    dt: the sample time of controller and plant, SCENARIO's (2 ms) unless given.

    The plant waits for two subscriptions of `state` (controller, recorder) before its first
    step; :func:`wait_for_recorder` before it is started keeps every message in the recording.
    """
    common = ['--ros-args', '--params-file', str(SCENARIO)]
    recorder = NodeProcess('recorder', common + ['-p', f'output:={tmp_path / "run.mcap"}'],
                           env=env)
    if dt is not None:
        common += ['-p', f'dt:={float(dt)!r}']
    controller = NodeProcess('controller', common, env=env)
    plant = NodeProcess('plant', common + ['-p', f'stop_time:={stop_time}',
                                           '-p', 'min_subscribers:=2'], env=env)
    return recorder, controller, plant


def set_plant_stop_time(ros, stop_time: float, plant: NodeProcess) -> bool:
    """
    Set the running plant's stop_time (simulated s): the run ends at the first k dt >= it.

    False if the plant ended first (its run is over either way).
    """
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    node = ros.node('stop_time_client')
    client = node.create_client(SetParameters, '/plant/set_parameters')
    if not ros.spin_until(client.service_is_ready, 30.0, until_exit=plant):
        assert plant.returncode is not None, 'no /plant/set_parameters'
        return False
    request = SetParameters.Request()
    request.parameters = [Parameter('stop_time', value=float(stop_time)).to_parameter_msg()]
    future = client.call_async(request)
    if not ros.spin_until(future.done, 30.0, until_exit=plant):
        assert plant.returncode is not None, 'set stop_time: the call timed out'
        return False
    result = future.result().results[0]
    assert result.successful, result.reason
    return True


def plant_summary(output: str) -> dict[str, str]:
    """Return the fields of the plant's summary line (steps, t, dropped, ...) in its output."""
    import re
    lines = re.findall(r'plant summary: (.*)', output)
    assert len(lines) == 1, output
    return dict(field.split('=', 1) for field in lines[0].split() if '=' in field)


def wait_for_recorder(ros, recorder: NodeProcess) -> None:
    """Wait until the graph shows the recorder's subscriptions (a started recorder process)."""
    watcher = ros.node('recorder_watcher')
    ok = ros.spin_until(lambda: all(watcher.count_subscribers(t) >= 1
                                    for t in ('/input', '/status', '/design')),
                        RECORDER_TIMEOUT, until_exit=recorder)
    assert ok, recorder.output()
