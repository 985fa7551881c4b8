"""The main job (README command 1) from a fresh clone, timed as a new user would see it.

    python bench/bench_main_job.py [--repo .] [--reference runs/sim_main] [--keep DIR]

Clones the repository's committed HEAD into a temporary directory, runs
``bash scripts/main.sh`` there (set-up: venv and colcon build; the beds: poured, nothing
cached; the six trials; the report) with a plain environment, stamps every output line with
the wall seconds since the start, and writes the figures into docs/BENCHMARKS.md (section
main_job): the total, the set-up, when each bed was ready, each trial's wall time, the ETA
lines against the time that was actually left, the load average, and the results next to a
reference campaign directory (the same plan, e.g. an earlier run). --keep copies the clone's
campaign report and summaries to DIR and the beds it poured to DIR/beds
(bench/bench_bed_protocol.py --new-campaign DIR --new-bed-dir DIR/beds reads them).
The clone is deleted at the end.
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

ETA_RE = re.compile(r'\[(\d+)/(\d+), ETA (\d+) min (\d+) s\]')


def _load() -> float:
    return os.getloadavg()[0]


def _sample_load(stop: threading.Event, samples: list[float]) -> None:
    while not stop.wait(15.0):
        samples.append(_load())


def _results(campaign: Path) -> dict[tuple[str, int], dict]:
    rows = {}
    path = campaign / 'report' / 'trials.csv'
    if not path.exists():
        return rows
    with open(path, newline='') as fh:
        for r in csv.DictReader(fh):
            rep = int(Path(r['bag']).parts[-3].rsplit('_r', 1)[1])
            rows[(r['condition'], rep)] = r
    return rows


def rest_check(campaign: Path, cut_s: float) -> list[str]:
    """When each trial's intruder stopped turning (ground truth /sim/pose in its bag), and
    how far its pose moved after ``cut_s`` s from the release: what shortening the physics
    (sim.physics_duration_s: the pose is held from then on) to ``cut_s`` would change."""
    import json
    import math

    from mcap_ros2.reader import read_ros2_messages

    lines = ['| trial | still within 0.01 deg after (s) | within 0.001 deg after (s) | '
             f'theta({cut_s:g} s) - final (deg) | x({cut_s:g} s) - final (mm) |',
             '|---|---|---|---|---|']
    for bag in sorted(campaign.glob('bags/*/bags/*/')):
        summary = json.loads((bag / 'trial_summary.json').read_text())
        t_rel = summary['release_stamp_ns'] * 1e-9
        ts, th, xs = [], [], []
        for mcap in sorted(bag.glob('*.mcap')):
            for m in read_ros2_messages(str(mcap), topics=['/sim/pose']):
                q = m.ros_msg.pose.orientation
                ts.append(m.ros_msg.header.stamp.sec + m.ros_msg.header.stamp.nanosec * 1e-9)
                th.append(math.degrees(2.0 * math.atan2(q.z, q.w)))
                xs.append(m.ros_msg.pose.position.x)
        if not ts:
            continue

        def still_after(tol: float, ts=ts, th=th, t_rel=t_rel) -> float:
            moving = [k for k in range(len(ts)) if abs(th[k] - th[-1]) > tol]
            return (ts[moving[-1]] - t_rel) if moving else 0.0

        k = min(range(len(ts)), key=lambda i: abs(ts[i] - t_rel - cut_s))
        lines.append(f'| {bag.parts[-3]} | {still_after(0.01):.3f} | {still_after(0.001):.3f} | '
                     f'{th[k] - th[-1]:.1e} | {1e3 * (xs[k] - xs[-1]):.1e} |')
    return lines


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    top = Path(__file__).resolve().parents[1]
    p.add_argument('--repo', type=Path, default=top)
    p.add_argument('--reference', type=Path, default=top / 'runs' / 'sim_main')
    p.add_argument('--keep', type=Path, default=None)
    p.add_argument('--no-write', action='store_true')
    p.add_argument('--rest-check', type=float, default=None, metavar='S',
                   help="only the rest check of the reference campaign's bags at S s after "
                   'the release (section main_job_rest): no clone, no run')
    args = p.parse_args()
    from _report import update_section

    if args.rest_check is not None:
        text = '\n'.join([f'Reference campaign `{args.reference.name}` (ground truth /sim/pose '
                          'of each bag; the pose is held after sim.physics_duration_s):', '',
                          *rest_check(args.reference, args.rest_check)])
        print(text)
        if not args.no_write:
            update_section('main_job_rest', 'The main job: when the intruder is at rest', text,
                           f'bench/bench_main_job.py --rest-check {args.rest_check:g}')
        return 0

    commit = subprocess.run(['git', '-C', str(args.repo), 'rev-parse', '--short', 'HEAD'],
                            capture_output=True, text=True, check=True).stdout.strip()
    clone = Path(tempfile.mkdtemp(prefix='sgi_main_job_'))
    env = {'PATH': '/usr/local/bin:/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/root'),
           'LANG': 'C.UTF-8', 'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '77')}
    lines: list[tuple[float, str]] = []
    samples: list[float] = []
    stop = threading.Event()
    sampler = threading.Thread(target=_sample_load, args=(stop, samples), daemon=True)
    load_before = _load()
    started = time.monotonic()
    sampler.start()
    try:
        subprocess.run(['git', 'clone', '-q', str(args.repo), str(clone)], check=True)
        proc = subprocess.Popen(['bash', 'scripts/main.sh'], cwd=clone, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for line in proc.stdout:
            stamp = time.monotonic() - started
            lines.append((stamp, line.rstrip('\n')))
            print(f'{stamp:7.1f} {line}', end='', flush=True)
        code = proc.wait()
        total = time.monotonic() - started
        stop.set()
        new = _results(clone / 'runs' / 'sim_main')
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for src, sub in ((clone / 'runs' / 'sim_main' / 'report', 'report'),
                             (clone / 'runs' / 'sim_main' / 'trials', 'trials'),
                             (clone / 'cache' / 'beds', 'beds')):
                if src.is_dir():
                    shutil.copytree(src, args.keep / sub, dirs_exist_ok=True)
    finally:
        stop.set()
        shutil.rmtree(clone, ignore_errors=True)
    load_after = _load()

    def first(pattern: str) -> float | None:
        return next((t for t, text in lines if re.search(pattern, text)), None)

    setup_s = first(r'^campaign ')
    beds = [(t, text) for t, text in lines if ': ready, ' in text and text.startswith('bed ')]
    trials = [(t, text) for t, text in lines if re.search(r'\] \S+ ok: rotation', text)]
    etas = []
    for t, text in lines:
        m = ETA_RE.search(text)
        if m:
            etas.append((t, 60 * int(m.group(3)) + int(m.group(4))))
    end_trials = trials[-1][0] if trials else total
    body = [f'Commit `{commit}` cloned into a temporary directory, `bash scripts/main.sh` '
            f'(exit code {code}) with a plain environment (PATH, HOME, ROS_DOMAIN_ID). Load '
            f'average (1 min) {load_before:.1f} before, '
            f'{max(samples) if samples else load_after:.1f} at most while it ran, '
            f'{load_after:.1f} after (2 cores; other work on the machine counts in it).', '',
            '| step | wall s from the start |', '|---|---|',
            f'| set-up done (venv, colcon build, kernel compile), campaign starts | '
            f'{setup_s:.0f} |' if setup_s is not None else '| set-up | n/a |']
    for t, text in beds:
        how = text.split('poured in ', 1)[-1].split(' (')[0]
        body.append(f'| {text.split(":", 1)[0]} ready (poured in {how}) | {t:.0f} |')
    for t, text in trials:
        tid = text.split('] ', 1)[1].split(' ok:', 1)[0]
        wall = text.rsplit('trial wall ', 1)[-1]
        body.append(f'| trial {tid} done (its wall {wall}) | {t:.0f} |')
    body += [f'| report written, end | {total:.0f} |', '',
             f'**Total {total / 60:.1f} min** (target 6 min on 2 cores).']
    if etas:
        body += ['', 'ETA as printed against the time that was actually left until the last '
                 'trial ended:', '', '| at s | ETA said s | left in fact s |', '|---|---|---|']
        for t, eta in etas:
            body.append(f'| {t:.0f} | {eta} | {end_trials - t:.0f} |')
    ref = _results(args.reference)
    if ref and new:
        body += ['', f'Results next to the reference campaign `{args.reference.name}` (same '
                 'plan; repetition r = bed seed r - 1):', '',
                 '| condition | seed | rotation deg ref | here | drift cm ref | here |',
                 '|---|---|---|---|---|---|']
        for key in sorted(set(ref) & set(new)):
            body.append(f'| {key[0]} | {key[1] - 1} | {float(ref[key]["rotation_deg"]):.2f} | '
                        f'{float(new[key]["rotation_deg"]):.2f} | '
                        f'{float(ref[key]["drift_cm"]):.3f} | {float(new[key]["drift_cm"]):.3f} |')
    text = '\n'.join(body)
    print(text)
    if not args.no_write:
        path = update_section('main_job', 'The main job from a fresh clone', text,
                              'bench/bench_main_job.py')
        print(f'written: {path}')
    return 0 if code == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
