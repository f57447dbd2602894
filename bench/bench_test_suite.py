# SPDX-License-Identifier: Apache-2.0
"""
`make test` on fresh clones, a baseline revision's suite and this one's, back to back.

    python bench/bench_test_suite.py --baseline REV [--revision HEAD] [--runs 3] [--keep]

Clones the repository once per run into a sibling of its folder (so that ``../shared`` with
the ROS 2 tools is found as from the repository itself), runs ``make venv`` and then
``make test`` there with localhost-only discovery, and prints a Markdown table: per run the
revision, the set-up time (a new venv from the pinned requirements), the time of
``make test`` (wall) and pytest's own figure, the host's busy CPU time during ``make test``
(``/proc/stat``, every process of the host: run it on an otherwise idle host) and that time
over the cores (the least wall time the same work can take here), pytest's counts, the exit
code, and the ratio of the test time to the baseline's. The baseline runs first, then the
revision --runs times in a row (this host's speed changes 2-4x between phases: compare within
one table). The machine reference of bench_design.py (64 x 64 real Schur form) is printed
before and after.
The logs stay in the clones with --keep (``make-test.log``). Not part of ``make bench``
(it takes the length of several suites): ``make bench-suite BASELINE=REV``.
"""
from __future__ import annotations

import argparse
import datetime
import os
from pathlib import Path
import platform
import re
import shutil
import subprocess
import sys
import time

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'bench'))

from bench_design import schur_ms  # noqa: E402

SUMMARY = re.compile(r'^=*\s*(?P<counts>(?:\d+ \w+(?:, )?)+).* in (?P<secs>[\d.]+)s', re.M)


def busy_cpu_s() -> float:
    """Return the host's CPU seconds so far (/proc/stat: user, nice, system, irq, softirq)."""
    try:
        fields = Path('/proc/stat').read_text().splitlines()[0].split()[1:]
    except OSError:
        return float('nan')
    user, nice, system, _idle, _iowait, irq, softirq = (int(v) for v in fields[:7])
    return (user + nice + system + irq + softirq) / os.sysconf('SC_CLK_TCK')


def _run(cmd: list[str], cwd: Path, log: Path) -> tuple[int, float, float]:
    """Run `cmd` in `cwd`, output to `log`: (exit code, wall s, host busy CPU s)."""
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    began, cpu = time.monotonic(), busy_cpu_s()
    with open(log, 'a') as out:
        code = subprocess.call(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL)
    return code, time.monotonic() - began, busy_cpu_s() - cpu


def one_run(label: str, revision: str, k: int, keep: bool) -> dict:
    """Clone `revision`, build its venv, run its `make test`; return the row's figures."""
    sha = subprocess.check_output(['git', '-C', str(REPO), 'rev-parse', '--short', revision],
                                  text=True).strip()
    clone = REPO.parent / f'bench-suite-{k}-{sha}'
    shutil.rmtree(clone, ignore_errors=True)
    subprocess.check_call(['git', 'clone', '-q', str(REPO), str(clone)])
    subprocess.check_call(['git', '-C', str(clone), 'checkout', '-q', sha])
    log = clone / 'make-test.log'
    try:
        venv_code, venv_s, _ = _run(['make', 'venv'], clone, log)
        code, test_s, cpu_s = (_run(['make', 'test'], clone, log) if venv_code == 0
                               else (venv_code, 0.0, float('nan')))
        text = log.read_text(errors='replace')
        found = SUMMARY.findall(text)
        counts, pytest_s = (found[-1][0], float(found[-1][1])) if found else ('no summary', 0)
        return {'label': label, 'sha': sha, 'venv_s': venv_s, 'test_s': test_s,
                'pytest_s': pytest_s, 'cpu_s': cpu_s, 'counts': counts, 'code': code,
                'log': str(log) if keep else ''}
    finally:
        if not keep:
            shutil.rmtree(clone, ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--baseline', required=True, help='the revision to compare with')
    parser.add_argument('--revision', default='HEAD', help='the revision measured (HEAD)')
    parser.add_argument('--runs', type=int, default=3, help='runs of the revision in a row')
    parser.add_argument('--keep', action='store_true', help='keep the clones and their logs')
    args = parser.parse_args()
    started = datetime.datetime.now(datetime.timezone.utc)
    print(f'machine reference: 64 x 64 real Schur form {schur_ms():.2f} ms (median of 200)',
          flush=True)
    rows = [one_run('baseline', args.baseline, 0, args.keep)]
    print(f"baseline {rows[0]['sha']}: {rows[0]['test_s']:.0f} s, {rows[0]['counts']}",
          flush=True)
    for k in range(1, args.runs + 1):
        rows.append(one_run(f'run {k}', args.revision, k, args.keep))
        print(f"run {k} {rows[-1]['sha']}: {rows[-1]['test_s']:.0f} s, {rows[-1]['counts']}",
              flush=True)
    after = schur_ms()
    print(f'\n`python bench/bench_test_suite.py --baseline {args.baseline} --runs {args.runs}`, '
          f'{platform.machine()}, {os.cpu_count()} cores, '
          f'{started:%Y-%m-%d %H:%M} UTC; machine reference after: {after:.2f} ms\n')
    cores = os.cpu_count() or 1
    print('| run | revision | make venv (s) | make test (s) | pytest (s) | host CPU (s) | '
          f'CPU / {cores} cores (s) | ratio | exit | pytest counts |')
    print('|---|---|---:|---:|---:|---:|---:|---:|---:|---|')
    base = rows[0]['test_s'] or float('nan')
    for r in rows:
        print(f"| {r['label']} | {r['sha']} | {r['venv_s']:.0f} | {r['test_s']:.0f} | "
              f"{r['pytest_s']:.0f} | {r['cpu_s']:.0f} | {r['cpu_s'] / cores:.0f} | "
              f"{r['test_s'] / base:.2f} | {r['code']} | {r['counts']} |")
    for r in rows:
        if r['log']:
            print(f"log of {r['label']}: {r['log']}")
    return 0 if all(r['code'] == 0 for r in rows[1:]) else 1


if __name__ == '__main__':
    sys.exit(main())
