# SPDX-License-Identifier: Apache-2.0
"""
Record the MCAP fixtures of test/data with real processes: plant + controller + recorder.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python test/data/make_fixtures.py [NAME ...]

Each scenario is one lockstep closed loop on a private ROS domain: the recorder and the plant
start first, the controller once a probe node sees them on the graph and a moment later (the
plant steps as soon as the controller has matched, and a volatile reader that matched later
would miss the first states; the controller's start-up design record is latched). The plant
exits at ``stop_time``, the recorder finishes when the plant is gone, the controller gets
SIGINT. A recording is kept only if it
holds every state stamp from t = 0 to stop_time, each answered by an input and a status
(a state the plant re-sent, its re-answer and the controller's u = 0 commands after the plant
stopped are kept: they are part of a real run, and ``ptstab check`` accounts for them).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402
from ptstab_ros.mcap_reader import read_run  # noqa: E402
import rosproc  # noqa: E402

PAPER_A = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -2.0, -2.0]
TWO_DI_A = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
TWO_DI_B = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]

SETTLE_S = 2.0

# T = 64 s for the paper example, 13 s for the two double integrators (automatic T):
# stop_time = T + 1 s.
SCENARIOS = {
    # The paper's example (config/paper_example.yaml) with a coarse sample time.
    'paper_dt0.05': {'A': PAPER_A, 'B': [0.0, 0.0, 0.0, 1.0], 'u_max': 1.0, 'omega': 'ball',
                     'D': 1.0, 'eta': 5.0, 'x0': [0.5, -0.5, 0.5, -0.5], 'dt': 0.05,
                     'stop_time': 65.0},
    # The paper's example at a coarse sample time the sampled loop tolerates: eta = 0 keeps
    # the spectral radius after T_c below 1 up to dt = 12.9 ms (Design.max_sample_time).
    'paper_eta0_dt0.01': {'A': PAPER_A, 'B': [0.0, 0.0, 0.0, 1.0], 'u_max': 1.0, 'omega': 'ball',
                          'D': 1.0, 'eta': 0.0, 'x0': [0.5, -0.5, 0.5, -0.5], 'dt': 0.01,
                          'stop_time': 65.0},
    # Two decoupled double integrators, two inputs.
    'two_di_dt0.02': {'A': TWO_DI_A, 'B': TWO_DI_B, 'u_max': 1.0, 'omega': 'ball', 'D': 1.0,
                      'eta': 5.0, 'x0': [0.5, 0.3, -0.4, 0.2], 'dt': 0.02, 'stop_time': 14.0},
    # The same at a sample time fine enough for the sampled loop to converge at T.
    'two_di_dt0.002': {'A': TWO_DI_A, 'B': TWO_DI_B, 'u_max': 1.0, 'omega': 'ball', 'D': 1.0,
                       'eta': 5.0, 'x0': [0.5, 0.3, -0.4, 0.2], 'dt': 0.002, 'stop_time': 14.0},
}


def _yaml_value(value: object) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return '[' + ', '.join(repr(float(v)) for v in value) + ']'
    return repr(float(value))


def write_params(path: Path, params: dict) -> None:
    lines = ['/**:', '  ros__parameters:', '    mode: lockstep']
    lines += [f'    {name}: {_yaml_value(value)}' for name, value in params.items()]
    path.write_text('\n'.join(lines) + '\n')


def _wait_graph(domain: int, timeout: float, procs: list) -> None:
    """
    Until the plant publishes /state and the recorder subscribes to it.

    (the recorder subscribes to a topic once it sees a publisher, like rosbag2, so /design only
    follows the controller).
    """
    with rosproc.RosContext(domain) as ros:
        probe = ros.node('fixture_probe')

        def ready() -> bool:
            for proc in procs:
                if proc.returncode is not None:
                    raise RuntimeError(f'{proc.cmd[0]} exited early:\n{proc.output()}')
            return (probe.count_subscribers('/state') >= 1
                    and probe.count_publishers('/state') >= 1)

        if not ros.spin_until(ready, timeout):
            raise RuntimeError(f'recorder/plant did not come up within {timeout:g} s:\n'
                               + '\n'.join(p.output() for p in procs))


def record(name: str, params: dict, out: Path, domain: int, workdir: Path) -> Path:
    """Run one closed loop; returns the path of the checked recording."""
    params_file = workdir / f'{name}.yaml'
    write_params(params_file, params)
    tmp_out = workdir / f'{name}.mcap'
    env = rosproc.child_env(domain, {'ROS_LOG_DIR': str(workdir / 'log')})
    ros_args = ['--ros-args', '--params-file', str(params_file)]
    started = time.monotonic()
    with rosproc.NodeProcess('recorder', ros_args + ['-p', f'output:={tmp_out}'], env) as rec, \
            rosproc.NodeProcess('plant', ros_args, env) as plant:
        _wait_graph(domain, 60.0, [rec, plant])
        # The plant waits for the controller; meanwhile the recorder matches the plant.
        time.sleep(SETTLE_S)
        with rosproc.NodeProcess('controller', ros_args + ['-p', 'use_sim_time:=true'],
                                 env):
            steps = round(params['stop_time'] / params['dt'])
            code = plant.wait(120.0 + steps / 100.0)
            if code != 0:
                raise RuntimeError(f'plant exited with {code}:\n{plant.output()}')
            code = rec.wait(30.0)
            if code != 0:
                raise RuntimeError(f'recorder exited with {code}:\n{rec.output()}')
    elapsed = time.monotonic() - started
    log = read_run(tmp_out)
    n_states = round(params['stop_time'] / params['dt']) + 1
    counts = {t.rsplit('/', 1)[-1]: c for t, c in log.counts().items()}
    problems = []
    stamps = np.unique(np.round(log.state.t / params['dt']))
    if not np.array_equal(stamps, np.arange(n_states)):
        problems.append(f'state stamps are not 0, dt, ..., stop_time ({len(stamps)} unique, '
                        f'expected {n_states})')
    for topic in ('input', 'status'):
        answered = np.unique(np.round(log.joint_series(topic).t / params['dt']))
        if not np.array_equal(answered, stamps):
            problems.append(f"{topic}: stamps do not match the states' ({len(answered)} unique)")
    if problems:
        raise RuntimeError(f'{name}: unusable recording: ' + '; '.join(problems))
    target = out / f'{name}.mcap'
    shutil.copyfile(tmp_out, target)
    print(f'{name}: {counts} in {elapsed:.1f} s, {target.stat().st_size} bytes -> {target.name}',
          file=sys.stderr)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('names', nargs='*', metavar='NAME',
                        help=f"scenarios to record (default: all of {', '.join(SCENARIOS)})")
    parser.add_argument('--out', type=Path, default=HERE, help='output directory')
    parser.add_argument('--attempts', type=int, default=3,
                        help='tries per scenario (a recording that missed a state is redone)')
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(SCENARIOS))
    if unknown:
        parser.error(f'unknown scenario(s) {unknown}; choose from {list(SCENARIOS)}')
    domain = rosproc.allocate_domain_id()
    try:
        with tempfile.TemporaryDirectory(prefix='ptstab_fixtures_') as tmp:
            for name in args.names or list(SCENARIOS):
                for attempt in range(1, args.attempts + 1):
                    try:
                        record(name, SCENARIOS[name], args.out, domain, Path(tmp))
                        break
                    except RuntimeError as exc:
                        print(f'{name}: attempt {attempt} failed: {exc}', file=sys.stderr)
                else:
                    return 1
    finally:
        rosproc.release_domain_id(domain)
    return 0


if __name__ == '__main__':
    sys.exit(main())
