# SPDX-License-Identifier: Apache-2.0
"""
`make demo`: plant, controller and recorder as three ROS 2 processes on the paper example.

Then `ptstab check` on the recorded MCAP; leaves runs/<name>/ with the file, a summary and a
figure.
"""
from __future__ import annotations

import argparse
from datetime import datetime
import json
import os
from pathlib import Path
import subprocess
import sys
import time

from .cli import default_params_file
from .core.design import Design
from .core.params import certified_from_params, load_params_file
from .core.system import DesignError
from .processes import allocate_domain, executable_command, node_env, stop

__all__ = ['main', 'run_demo']

DEMO_DOMAINS = range(140, 160)
# discovery between the controller's and the recorder's endpoints after both are on the graph
SETTLE_S = 1.5


def _progress_node(domain: int, total: float):
    """Return a /clock subscriber in this process: shows the simulated time reached."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('ptstab_demo_progress', context=ctx)
    latest = [0.0]
    node.create_subscription(
        Clock,
        '/clock',
        lambda m: latest.__setitem__(0, m.clock.sec + m.clock.nanosec * 1e-9),
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    return ctx, node, executor, latest


def run_demo(out_root: Path, name: str | None, params_file: str) -> tuple[Path, bool]:
    """Run the three nodes, check the recording; (run directory, all claims hold)."""
    params = load_params_file(params_file, 'controller')
    # offline first: a bad file fails here, clearly; T may be chosen for a certified epsilon
    design, _ = certified_from_params(params)
    stop_time = design.T + 1.0
    name = name or f'paper_example-{datetime.now():%Y%m%d-%H%M%S}'
    run_dir = out_root / name
    run_dir.mkdir(parents=True, exist_ok=True)
    mcap = run_dir / 'run.mcap'
    domain, lock = allocate_domain(DEMO_DOMAINS)
    env = node_env(domain, {'ROS_LOG_DIR': str(run_dir / 'ros_log')})
    common = ['--ros-args', '--params-file', params_file]
    logs = {}

    def start(exe, extra):
        logs[exe] = open(run_dir / f'{exe}.log', 'w')
        return subprocess.Popen(executable_command(exe, env) + common + extra, env=env,
                                stdout=logs[exe], stderr=subprocess.STDOUT)

    print(f'demo: paper example, D = {design.spec.omega.D:g}, T = {design.T:g} s, lockstep '
          f"dt = {params.get('dt', 0.001)} s, ROS_DOMAIN_ID = {domain}, run directory {run_dir}")
    t0 = time.monotonic()
    procs = {}
    try:
        procs['recorder'] = start('recorder', ['-p', f'output:={mcap}'])
        procs['controller'] = start('controller', [])
        ctx, node, executor, latest = _progress_node(domain, stop_time)
        last_print = 0.0
        try:
            # The plant last, as README's terminals: it steps as soon as a controller answers,
            # so the recorder must have subscribed to the controller's topics by then (it does
            # once it sees their publishers), or the file misses the first inputs and status.
            # min_subscribers 2: the plant's first state waits for the recorder's reader too.
            deadline = time.monotonic() + 60.0
            while not all(node.count_subscribers(t) >= 1 for t in ('/input', '/status',
                                                                   '/design')):
                executor.spin_once(timeout_sec=0.1)
                for exe in ('controller', 'recorder'):
                    if procs[exe].poll() is not None:
                        raise RuntimeError(f'{exe} exited early with code {procs[exe].returncode};'
                                           f" see {run_dir / (exe + '.log')}")
                if time.monotonic() > deadline:
                    raise RuntimeError('controller and recorder did not come up within 60 s')
            # discovery: the graph shows a subscription before its reader has matched
            settle = time.monotonic() + SETTLE_S
            while time.monotonic() < settle:
                executor.spin_once(timeout_sec=0.1)
            # no use_sim_time: the maneuver clock is the state stamps, and a /clock subscription
            # would cost the controller one more callback per step
            procs['plant'] = start('plant', ['-p', 'mode:=lockstep',
                                             '-p', f'stop_time:={stop_time}',
                                             '-p', 'min_subscribers:=2'])
            while procs['plant'].poll() is None:
                # Not a callback per /clock message (one per step: a third of a core at the
                # loop's rate, taken from the loop on a 2-core host): every 0.5 s the newest one
                # (depth 1) is taken.
                time.sleep(0.5)
                executor.spin_once(timeout_sec=0)
                for exe in ('controller', 'recorder'):
                    if procs[exe].poll() is not None:
                        raise RuntimeError(f'{exe} exited early with code {procs[exe].returncode};'
                                           f" see {run_dir / (exe + '.log')}")
                now = time.monotonic()
                if now - last_print > 1.0 or procs['plant'].poll() is not None:
                    last_print = now
                    frac = latest[0] / stop_time
                    bar = '#' * int(30 * frac)
                    sys.stdout.write(f'\r  simulated t = {latest[0]:6.1f} / {stop_time:.1f} s '
                                     f'[{bar:<30}] wall {now - t0:5.1f} s')
                    sys.stdout.flush()
        finally:
            executor.shutdown()
            node.destroy_node()
            ctx.try_shutdown()
        print()
        if procs['plant'].returncode != 0:
            raise RuntimeError(
                f'plant exited with code {procs["plant"].returncode}; see {run_dir / "plant.log"}'
            )
        try:   # the recorder finishes by itself once the plant is gone
            procs['recorder'].wait(15.0)
        except subprocess.TimeoutExpired:
            stop(procs['recorder'])
    finally:
        for proc in procs.values():
            stop(proc)
        for fh in logs.values():
            fh.close()
        os.close(lock)
    wall = time.monotonic() - t0
    return _summarize(run_dir, mcap, design, wall)


def _summarize(run_dir: Path, mcap: Path, design: Design, wall: float) -> tuple[Path, bool]:
    from .check import analyze_run, format_report, plot_checked_run
    check, run, t, u = analyze_run(mcap)
    png = run_dir / 'run.png'
    plot_checked_run(str(png), run, t, u)
    rep = check.report
    import numpy as np
    inside = (t >= 0) & (t < design.T)
    dt = np.diff(t[inside]).mean() if inside.sum() > 1 else 0.0
    E_u = float(np.nansum(u[inside] ** 2) * dt)
    summary = {'design': design.to_dict(), 'u_max': rep['input_bound']['max_abs_u'],
               'E_u': E_u, 'x_norm_T': (rep['convergence'].get('x_T_rel') or float('nan'))
               * rep['convergence']['x0_norm'], 'checks': rep, 'wall_time_s': wall,
               'files': {'mcap': mcap.name, 'figure': png.name}}
    (run_dir / 'summary.json').write_text(json.dumps(summary, indent=1, default=float))
    d = design
    lines = [
        f'# Run {run_dir.name}',
        '',
        f'Paper example (Xie & Zhou, Section 4), law {d.law}, {d.schedule} schedule, eta = '
        f'{d.eta:g}.',
        '',
        '| design | value |',
        '|---|---|',
        *[
            f'| {k} | {v:.6g} |' if isinstance(v, float) else f'| {k} | {v} |'
            for k, v in d.summary().items()
        ],
        '',
        '| result | value |',
        '|---|---|',
        f'| u_max = max \\|u\\| | {summary["u_max"]:.6g} |',
        f'| E_u = integral of u^2 over [0, T] | {E_u:.6g} |',
        f'| \\|\\|x(T)\\|\\| | {summary["x_norm_T"]:.3e} |',
        f'| wall time | {wall:.1f} s |',
        '',
        '## ptstab check',
        '',
        '```',
        format_report(rep),
        '```',
        '',
        f'![run]({png.name})',
        '',
    ]
    (run_dir / 'summary.md').write_text('\n'.join(lines))
    print(format_report(rep))
    print(
        f'demo: {"all claims hold" if check.all_hold else "A CLAIM FAILED"}; wall time {wall:.1f} '
        's'
    )
    print(f'demo: results in {run_dir}/ (run.mcap, summary.md, summary.json, run.png)')
    latest = run_dir.parent / 'latest'
    try:
        if latest.is_symlink() or latest.exists():
            latest.unlink()
        latest.symlink_to(run_dir.name)
    except OSError:
        pass
    return run_dir, check.all_hold


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='ptstab-demo', description=__doc__)
    parser.add_argument('--out', default='runs', help='directory for runs (default: runs)')
    parser.add_argument('--name', help='run name (default: paper_example-<date>-<time>)')
    parser.add_argument('--params-file', default=None, help='default: the installed paper example')
    args = parser.parse_args(argv)
    try:
        _, all_hold = run_demo(
            Path(args.out), args.name, args.params_file or default_params_file()
        )
    except (DesignError, ValueError, RuntimeError) as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
    return 0 if all_hold else 1


if __name__ == '__main__':
    sys.exit(main())
