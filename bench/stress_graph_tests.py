"""Graph tests run again and again while other processes keep every core busy.

Starts ``--hogs`` processes that spin on the CPU (default: one per core), then runs pytest
on the given tests ``--runs`` times in a row (each run in its own ROS domain), and counts
the passes; the hogs are ended by pid. Writes the ``graph_stress`` section of
docs/BENCHMARKS.md with the machine, the load and each run's result.

    python bench/stress_graph_tests.py --runs 5 tests/sim_node/test_sim_mode_on.py ...
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import subprocess
import sys
import time

TOP = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TOP / 'bench'))
HOG = 'while True:\n    pass\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('tests', nargs='+', help='pytest paths or node ids')
    ap.add_argument('--runs', type=int, default=5)
    ap.add_argument('--hogs', type=int, default=os.cpu_count() or 2,
                    help='CPU-spinning processes beside the tests')
    ap.add_argument('--no-write', action='store_true')
    ns = ap.parse_args(argv)
    hogs = [subprocess.Popen([sys.executable, '-c', HOG]) for _ in range(ns.hogs)]
    results = []
    try:
        for run in range(ns.runs):
            env = {**os.environ, 'SGI_TEST_DOMAIN_ID': str(150 + run % 50),
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
            load = os.getloadavg()[0]
            started = time.monotonic()
            done = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                                   *ns.tests], cwd=TOP, env=env, capture_output=True,
                                  text=True)
            wall = time.monotonic() - started
            tail = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else ''
            failed = re.findall(r'^FAILED (\S+)', done.stdout, re.MULTILINE)
            results.append((run + 1, done.returncode, tail, failed, wall, load))
            print(f'run {run + 1}/{ns.runs}: exit {done.returncode}, {tail} ({wall:.0f} s, '
                  f'load {load:.1f})', flush=True)
    finally:
        for hog in hogs:
            hog.terminate()
        for hog in hogs:
            hog.wait(timeout=10)
    passed = sum(1 for r in results if r[1] == 0)
    lines = [f'{ns.hogs} CPU-spinning processes beside the tests (one per core), then '
             f'`pytest {" ".join(ns.tests)}` {ns.runs} times in a row: **{passed} of '
             f'{ns.runs} runs passed**.', '',
             '| run | exit | pytest summary | failed | wall s | load avg (1 min) at start |',
             '|---|---|---|---|---|---|']
    for run, code, tail, failed, wall, load in results:
        lines.append(f"| {run} | {code} | {tail} | {', '.join(failed) or '-'} | {wall:.0f} | "
                     f'{load:.1f} |')
    text = '\n'.join(lines) + '\n'
    print(text)
    if not ns.no_write:
        from _report import update_section

        update_section('graph_stress', 'Graph tests under load', text,
                       'bench/stress_graph_tests.py')
    return 0 if passed == ns.runs else 1


if __name__ == '__main__':
    sys.exit(main())
