"""What the whole graph costs on top of the plant: the same trial on the engine alone and
through sim_node + controller_node + recorder_node + the trial runner, side by side.

For each plant, in one run on one machine, alternating:

- **engine alone**: the plant stepped in this process sample by sample (500 Hz) with the
  lab's threshold rule deciding the pump from the true omega (``sgi_dem.trial.run_trial``
  for the DEM; the same loop over :class:`sgi_sim.sim_clock.PlantStepper` for the scripted
  stand-in), timed from the release to the end of the physics;
- **graph**: ``sim_graph_trial`` with the same plant, bed, threads and physics duration
  (the controller on its lab defaults, in lockstep); the physics part is timed from
  sim_node's own log (``SGI_SIM_HOP_LOG``: the wall time each sample went out), from the
  sample at the release to the sample ``--duration`` later. The whole program's wall time
  (process start-up, calibration, arm, bag, release, rest, disarm, bag close) is reported
  next to it.

Ratio = graph physics wall / engine-alone physics wall. Writes the ``graph_overhead``
section of docs/BENCHMARKS.md.

    python bench/bench_graph_overhead.py [--plants dem scripted] [--rounds 1] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

TOP = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TOP / 'bench'))
RATE_HZ = 500


def engine_alone(plant: str, duration_s: float, bed_seed: int, threads: int) -> float:
    """Wall seconds of ``duration_s`` of physics on the plant alone, rule in the loop."""
    from sgi_common.condition import TrialCondition
    from sgi_common.control.trial_controller import threshold_controller

    condition = TrialCondition(ballast_units=2, mode='threshold', omega_start_dps=70.0)
    if plant == 'dem':
        from sgi_dem.bed import get_bed
        from sgi_dem.scene import default_scene
        from sgi_dem.trial import run_trial

        scene = default_scene()
        bed = get_bed(scene, bed_seed)
        result = run_trial(scene, condition, bed_seed, threshold_controller,
                           duration_s=duration_s, bed=bed, threads=threads)
        return float(result.wall_s)
    from sgi_sim.plant import HoldAfter, ScriptedPlant
    from sgi_sim.sim_clock import NS_PER_S, ActuationQueue, PlantStepper, SampleClock

    stepper = PlantStepper(HoldAfter(ScriptedPlant(), duration_s), SampleClock(RATE_HZ, 0),
                           ActuationQueue(0.005))
    controller = threshold_controller(condition)
    started = time.perf_counter()
    stepper.plant.release()
    duty = controller.start(0.0)
    for _ in range(round(duration_s * RATE_HZ)):
        result = stepper.step()
        new = controller.sample(result.stamp_ns / NS_PER_S, result.state.omega_rad_s)
        if new != duty:
            duty = new
            stepper.command('pump', duty)
    return time.perf_counter() - started


def graph(plant: str, duration_s: float, bed_seed: int, threads: int) -> dict:
    """One sim_graph_trial: physics wall s (sim_node's log), whole wall s, outcome."""
    with tempfile.TemporaryDirectory(prefix='sgi-graph-bench-') as work:
        hop_log = Path(work) / 'hops.txt'
        env = {**os.environ, 'SGI_SIM_HOP_LOG': str(hop_log),
               'ROS_DOMAIN_ID': str(100 + os.getpid() % 100)}
        started = time.monotonic()
        done = subprocess.run(
            [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', plant,
             '--bed-seed', str(bed_seed), '--threads', str(threads),
             '--physics-duration-s', repr(duration_s), '--output-dir', work],
            env=env, capture_output=True, text=True, timeout=3600)
        whole_s = time.monotonic() - started
        if done.returncode != 0:
            raise RuntimeError(f'sim_graph_trial {plant} exited {done.returncode}:\n'
                               f'{done.stdout[-2000:]}{done.stderr[-2000:]}')
        summary = json.loads(next(Path(work).glob('*.json')).read_text())
        release_ns = int(summary['release_stamp_ns'])
        end_ns = release_ns + round(duration_s * 1e9)
        published = {int(stamp): float(t) for stamp, t, *_ in
                     (line.split() for line in hop_log.read_text().splitlines())}
        first = min(s for s in published if s >= release_ns)
        last = min(s for s in published if s >= end_ns)
        return {'physics_s': published[last] - published[first], 'whole_s': whole_s,
                'outcome': summary['outcome'], 'rotation_deg': summary.get('rotation_deg')}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--plants', nargs='+', choices=('dem', 'scripted'),
                    default=['scripted', 'dem'])
    ap.add_argument('--duration', type=float, default=0.6, help='s of physics')
    ap.add_argument('--bed-seed', type=int, default=0)
    ap.add_argument('--threads', type=int, default=1, help="the DEM engine's threads")
    ap.add_argument('--rounds', type=int, default=1, help='engine/graph pairs per plant')
    ap.add_argument('--no-write', action='store_true')
    ns = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'dem' in ns.plants:  # the bed (poured once and cached) and numba's compile, untimed
        engine_alone('dem', 0.002, ns.bed_seed, ns.threads)
    rows = []
    for plant in ns.plants:
        for _ in range(ns.rounds):
            load = os.getloadavg()[0]
            alone = engine_alone(plant, ns.duration, ns.bed_seed, ns.threads)
            through = graph(plant, ns.duration, ns.bed_seed, ns.threads)
            rows.append((plant, alone, through, load, os.getloadavg()[0]))
            print(f'{plant}: engine alone {alone:.3f} s, graph physics '
                  f'{through["physics_s"]:.3f} s (whole {through["whole_s"]:.1f} s, '
                  f'{through["outcome"]})', flush=True)
    lines = ['| plant | engine alone: wall s | graph: physics wall s | graph / engine alone | '
             'graph: whole program wall s | outcome | load avg before / after |',
             '|---|---|---|---|---|---|---|']
    for plant, alone, through, load0, load1 in rows:
        lines.append(f"| {plant} | {alone:.3f} | {through['physics_s']:.3f} | "
                     f"{through['physics_s'] / alone:.2f} | {through['whole_s']:.1f} | "
                     f"{through['outcome']} | {load0:.1f} / {load1:.1f} |")
    text = (f'{ns.duration} s of physics, ballast 2, threshold 70 deg/s, bed seed '
            f'{ns.bed_seed}, {ns.threads} engine thread(s), IMU at {RATE_HZ} Hz, engine alone '
            'and graph alternating in one run (bench/bench_graph_overhead.py docstring).\n\n'
            + '\n'.join(lines) + '\n')
    print(text)
    if not ns.no_write:
        from _report import update_section

        update_section('graph_overhead', 'A trial through the whole graph against the plant '
                       'alone', text, 'bench/bench_graph_overhead.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
