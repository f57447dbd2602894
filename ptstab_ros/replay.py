# SPDX-License-Identifier: Apache-2.0
"""`ptstab replay`: feed a recorded state stream to a live controller and compare its inputs."""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any, Mapping, Sequence
import warnings

import numpy as np

from .core.params import params_from_spec, parse_value
from .mcap_reader import TruncatedRunWarning
from .param_schema import schema
from .processes import allocate_domain, executable_command, node_env, stop
from .protocol import CLOCK, INPUT, NS_PER_S, split_ns, stamp_ns, STATE, state_names
from .run_loader import load_run, LoadedRun, RunRecord

__all__ = ['IDENTICAL_TOL', 'REPLAY_DOMAIN_IDS', 'replay_run']

# Same code, same doubles, same maneuver time: a replay without overrides must give the
# recorded inputs up to rounding noise of the order of one ulp of |u| <= u_max.
IDENTICAL_TOL = 1e-12
# Kept apart from the test suite's ids (1..101) and the manual range (101..120); the lock
# files are the test helpers' (test/rosproc.py), so concurrent replays never share a domain.
REPLAY_DOMAIN_IDS = range(160, 231)
STEP_TIMEOUT = 10.0        # s of wall time for one input before the replay gives up
RESEND_PERIOD = 0.5        # s of wall time before an unanswered state is published again
PROGRESS_PERIOD = 2.0      # s of wall time between progress lines
STOP_TIMEOUT = 10.0
CONTROLLER_PARAMETERS = schema().node('controller')


def _overrides(params: Sequence[str]) -> dict[str, Any]:
    out = {}
    for item in params:
        name, sep, value = item.partition('=')
        if not sep or not name.strip():
            raise ValueError(f'--param expects NAME=VALUE, got {item!r}')
        out[name.strip()] = parse_value(value)
    return out


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_scalar(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return '"' + str(value).replace('"', '\\"') + '"'


def _first_record(run: LoadedRun) -> RunRecord:
    return run.governing[0] if run.governing else run.last


def controller_parameters(run: LoadedRun, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Parameters that rebuild the controller of the run's first governing design record."""
    rec = _first_record(run)
    p = params_from_spec(rec.record.spec)
    p['eta'] = float(rec.eta)
    p['maneuver_start'] = rec.start_ns / NS_PER_S
    p['use_sim_time'] = True
    # A replay is paced by this process: a wall-time gap must not turn the controller stale.
    p['stale_timeout'] = 3600.0
    p.update(_typed(overrides))
    return p


def _typed(overrides: Mapping[str, Any]) -> dict[str, Any]:
    p = {}
    for name, value in overrides.items():
        # '--param eta=2' parses as an int; rcl refuses an integer for a double parameter.
        param = CONTROLLER_PARAMETERS.get(name)
        p[name] = value if param is None else param.coerce(value)
    return p


def _write_params(path: Path, params: Mapping[str, Any]) -> None:
    lines = ['/**:', '  ros__parameters:']
    lines += [f'    {k}: {_yaml_scalar(v)}' for k, v in params.items()]
    path.write_text('\n'.join(lines) + '\n')


def transition(prev: RunRecord, rec: RunRecord, overrides: Mapping[str, Any]
               ) -> list[tuple[str, Any]]:
    """
    Return the requests that take a controller from record `prev` to `rec` at the next state.

    ("set", {name: value}) sets parameters atomically, ("start", None) and ("stop", None)
    call ~/start and ~/stop; in this order, as the controller composes them (a later request
    overrides an earlier one). Parameters in `overrides` stay as the user set them.
    """
    steps: list[tuple[str, Any]] = []
    old, new = params_from_spec(prev.record.spec), params_from_spec(rec.record.spec)
    changed = {k: v for k, v in new.items() if k not in ('eta', 'n') and old.get(k) != v
               and k not in overrides}
    if changed:
        steps.append(('set', changed))
    if rec.record.zero_input and not prev.record.zero_input:
        steps.append(('stop', None))
    restart = bool(changed) or (rec.start_ns == rec.effective_from_ns
                                and rec.start_ns != prev.start_ns)
    if not rec.record.zero_input and (restart or prev.record.zero_input):
        steps.append(('start', None))
        restart = True
    params: dict[str, Any] = {}
    if rec.eta != prev.eta and 'eta' not in overrides:
        params['eta'] = float(rec.eta)
    expected_start = rec.effective_from_ns if restart else prev.start_ns
    if rec.start_ns != expected_start and 'maneuver_start' not in overrides:
        params['maneuver_start'] = rec.start_ns / NS_PER_S
    if params:
        steps.append(('set', params))
    return steps


class _Replayer:
    """The replay's own node: /clock and state out, input in, the controller's services."""

    def __init__(self, domain: int) -> None:
        from rcl_interfaces.srv import SetParametersAtomically
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger

        from .protocol import PEER_QOS

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node('ptstab_replay', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clock_pub = self.node.create_publisher(Clock, CLOCK, PEER_QOS)
        self.state_pub = self.node.create_publisher(JointState, STATE, PEER_QOS)
        self.inputs: dict[int, np.ndarray] = {}
        self.input_sub = self.node.create_subscription(JointState, INPUT, self._on_input,
                                                       PEER_QOS)
        self.Clock, self.JointState = Clock, JointState
        self.clients = {
            'set': self.node.create_client(SetParametersAtomically,
                                           'controller/set_parameters_atomically'),
            'start': self.node.create_client(Trigger, 'controller/start'),
            'stop': self.node.create_client(Trigger, 'controller/stop')}

    def _on_input(self, msg) -> None:
        self.inputs.setdefault(stamp_ns(msg.header.stamp), np.array(msg.effort, dtype=float))

    def matched(self) -> bool:
        # Matched both ways: the graph knowing the controller's input writer is not enough,
        # an input written before this reader matched it is lost (volatile durability).
        return (self.state_pub.get_subscription_count() > 0
                and self.clock_pub.get_subscription_count() > 0
                and self.input_sub.get_publisher_count() > 0
                and all(client.service_is_ready() for client in self.clients.values()))

    def request(self, kind: str, params: Mapping[str, Any] | None, proc: subprocess.Popen
                ) -> None:
        """One transition step (see :func:`transition`); ValueError if it is refused."""
        client = self.clients[kind]
        request = client.srv_type.Request()
        if kind == 'set':
            from rclpy.parameter import Parameter
            request.parameters = [Parameter(k, value=v).to_parameter_msg()
                                  for k, v in params.items()]
        future = client.call_async(request)
        if not self.spin_until(future.done, STEP_TIMEOUT, proc):
            raise ValueError(f"controller did not answer {kind} {params or ''} within "
                             f'{STEP_TIMEOUT:g} s')
        result = future.result()
        if kind == 'set':
            ok, reason = result.result.successful, result.result.reason
        else:
            ok, reason = result.success, result.message
        if not ok:
            raise ValueError(f"controller refused {kind} {params or ''}: {reason}")

    def publish(self, stamp_ns: int, x: np.ndarray, names: list[str]) -> None:
        clock = self.Clock()
        clock.clock.sec, clock.clock.nanosec = split_ns(stamp_ns)
        self.clock_pub.publish(clock)
        msg = self.JointState()
        msg.header.stamp = clock.clock
        msg.name = names
        msg.position = [float(v) for v in x]
        self.state_pub.publish(msg)

    def exchange(self, stamp_ns: int, x: np.ndarray, names: list[str],
                 proc: subprocess.Popen) -> bool:
        """
        Publish the state stamped `stamp_ns` until its input comes; False after STEP_TIMEOUT s.

        Re-published every RESEND_PERIOD s, as the lockstep plant does: the controller answers
        the same stamp and x again with the same input, so a sample lost in discovery's first
        moments delays the step instead of ending the replay.
        """
        deadline = time.monotonic() + STEP_TIMEOUT
        while True:
            self.publish(stamp_ns, x, names)
            wait = min(RESEND_PERIOD, deadline - time.monotonic())
            if self.spin_until(lambda: stamp_ns in self.inputs, wait, proc):
                return True
            if time.monotonic() >= deadline or proc.poll() is not None:
                return False

    def spin_until(self, predicate, timeout: float, proc: subprocess.Popen) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline or proc.poll() is not None:
                return predicate()
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def _tail(path: Path, lines: int = 5) -> str:
    try:
        text = path.read_text(errors='replace').strip().splitlines()
    except OSError:
        return ''
    return ' | '.join(text[-lines:])


def replay(path: str | Path, overrides: Mapping[str, Any], timeout: float,
           progress=None, domain_id: int | None = None) -> dict[str, Any]:
    """
    Replay a run through a new controller process; the comparison as a dict.

    The recorded states (each stamp once, in file order) are published one at a time,
    /clock first, then the state, waiting for the input of the same stamp before the next.
    Before the state from whose stamp a design record governs, the controller gets the
    requests that put that record in force (:func:`transition`: parameters, ~/start,
    ~/stop), as the recorded controller got them. Each new input is compared with the first
    recorded input of that stamp. ``domain_id`` None: a free id of REPLAY_DOMAIN_IDS, held
    for the replay.

    Raises
    ------
    ValueError
        An unusable run file, a controller that exits (e.g. an override gives an invalid
        design: its message is quoted) or does not come up within ``timeout`` s, or an
        input that does not come within STEP_TIMEOUT s.

    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', TruncatedRunWarning)
        run = load_run(path)
    if run.log.truncated:
        print(f"ptstab replay: warning: {' '.join(run.log.warning.split())}", file=sys.stderr)
    changes = [(rec.effective_from_ns, transition(prev, rec, overrides))
               for prev, rec in zip(run.governing, run.governing[1:])]
    recorded: dict[int, np.ndarray] = {}
    for stamp, u in zip(run.input_ns, run.u):
        recorded.setdefault(int(stamp), u)
    params = controller_parameters(run, overrides)
    names = state_names(run.n)
    domain, lock = (
        (domain_id, None) if domain_id is not None else allocate_domain(REPLAY_DOMAIN_IDS)
    )
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix='ptstab_replay_') as tmp:
        tmp_path = Path(tmp)
        params_file = tmp_path / 'params.yaml'
        _write_params(params_file, params)
        env = node_env(domain, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
        env.setdefault('ROS_LOG_DIR', str(tmp_path / 'log'))
        err_path = tmp_path / 'controller.err'
        cmd = executable_command('controller', env) + [
            '--ros-args',
            '--params-file',
            str(params_file),
        ]
        replayer = None
        with open(err_path, 'wb') as err:
            proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=err)
        try:
            replayer = _Replayer(domain)
            if not replayer.spin_until(replayer.matched, timeout, proc):
                if proc.poll() is not None:
                    raise ValueError(f'controller exited with code {proc.returncode}: '
                                     f'{_tail(err_path)}')
                raise ValueError(f'controller did not come up within {timeout:g} s')
            ready = time.monotonic()
            diffs = np.full(len(run.state_ns), np.nan)
            next_progress = ready + PROGRESS_PERIOD
            for k, (stamp, x) in enumerate(zip(run.state_ns, run.x)):
                stamp = int(stamp)
                while changes and changes[0][0] <= stamp:
                    for kind, params in changes.pop(0)[1]:
                        replayer.request(kind, params, proc)
                if not replayer.exchange(stamp, x, names, proc):
                    raise ValueError(
                        f'no input for the state stamped {stamp / NS_PER_S:.9f} s '
                        f'({k + 1} of {len(run.state_ns)}) within {STEP_TIMEOUT:g} s'
                        + (f'; controller exited with {proc.returncode}: {_tail(err_path)}'
                           if proc.poll() is not None else ''))
                if stamp in recorded:
                    diffs[k] = float(np.max(np.abs(replayer.inputs[stamp] - recorded[stamp])))
                if progress is not None and time.monotonic() >= next_progress:
                    next_progress += PROGRESS_PERIOD
                    progress(k + 1, len(run.state_ns))
            finished = time.monotonic()
        finally:
            if replayer is not None:
                replayer.close()
            code = stop(proc, STOP_TIMEOUT)
            if lock is not None:
                os.close(lock)
    compared = ~np.isnan(diffs)
    t = (run.state_ns - run.last.start_ns) / NS_PER_S
    worst = int(np.nanargmax(diffs)) if compared.any() else None
    return {
        'file': str(run.log.path), 'overrides': dict(overrides), 'domain_id': domain,
        'states': len(run.state_ns), 'compared': int(compared.sum()),
        'records': len(run.governing),
        'max_difference': float(diffs[worst]) if worst is not None else None,
        'at_t': float(t[worst]) if worst is not None else None,
        'nonzero': int(np.sum(diffs[compared] > 0)),
        'startup_s': ready - started, 'replay_s': finished - ready,
        'steps_per_s': len(run.state_ns) / max(finished - ready, 1e-9),
        'controller_exit': code,
    }


def replay_run(path: str | Path, params: list[str], timeout: float) -> int:
    """
    `ptstab replay`: print the comparison; the exit code of the claim.

    Parameters
    ----------
    path : str or Path
        Run file (MCAP) of the recorder.
    params : list of str
        ``NAME=VALUE`` overrides of controller parameters (values as YAML / '1,2,3').
    timeout : float
        Seconds to wait for the controller to come up (it builds its design first).

    Returns
    -------
    int
        Without overrides: 0 if every replayed input equals the recorded one within
        IDENTICAL_TOL (1e-12), else 1. With overrides: 0 (the differences are the result).

    Notes
    -----
    The controller gets the last design record's spec as parameters (``params_from_spec``),
    its ``eta`` and its resolved ``maneuver_start``, ``use_sim_time:=true``, then the
    overrides; it runs on a free ROS_DOMAIN_ID of REPLAY_DOMAIN_IDS with localhost-only
    discovery and is stopped with SIGINT at the end.

    """
    overrides = _overrides(params)

    def progress(done: int, total: int) -> None:
        print(f'ptstab replay: {done}/{total} states', file=sys.stderr)

    print(f'ptstab replay: {path}: starting the controller'
          + (f" with {', '.join(params)}" if params else ''), file=sys.stderr)
    result = replay(path, overrides, timeout, progress)
    where = ('' if result['at_t'] is None
             else f" at t = {result['at_t']:.6g} s")
    print(f"replayed {result['states']} states in {result['replay_s']:.2f} s "
          f"({result['steps_per_s']:.0f} steps/s; controller start-up "
          f"{result['startup_s']:.1f} s, exit code {result['controller_exit']})")
    max_diff = result['max_difference']
    print(f"compared {result['compared']} inputs: max |u_replay - u_recorded| = "
          f"{'-' if max_diff is None else f'{max_diff:.3g}'}{where}; "
          f"{result['nonzero']} differ")
    if overrides:
        print(f"overrides {', '.join(params)}: differences reported, no claim")
        return 0
    holds = result['compared'] > 0 and max_diff <= IDENTICAL_TOL
    print(f"claim: identical within {IDENTICAL_TOL:g}: {'holds' if holds else 'FAILS'}")
    return 0 if holds else 1
