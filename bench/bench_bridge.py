"""bridge_node against the intruder emulator on loopback: throughput, losses, latency, stamps.

Each row is one session of ``sgi_bridge.demo.run_session``: release + intruder emulators
(scripted rotation, 50 ppm drift, loop jitter, 2 ms reply jitter, ground-truth file) and
the installed ``bridge_node`` as separate processes, a raw subscriber in this process. Figures:
samples published per second, published/expected, missing, duplicates, sample-to-receive
latency (subscriber receive time minus the emulator's true sample time), stamp error
(|stamp - truth|), the pump command round trip (``pump/command`` published -> duty visible
in ``GET /info``) and the bridge's CPU time per 1000 samples (/proc/<pid>/stat).
Then the fault timeline (``sgi_bridge.demo.run_fault_timeline``): a board with contract
1.1's loop jitter through a reboot with a ``t_us`` wrap, slow replies, bad rows, 5xx, an
outage and oversized bodies, healthy stretches between; per phase the published fraction of
the samples the board took and the stamp error. Writes the ``bridge`` section of
docs/BENCHMARKS.md.

Run from the repository root: ``source scripts/env.sh && python bench/bench_bridge.py
[--seconds 60]``
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))

from _report import update_section  # noqa: E402
from sgi_bridge.demo import run_fault_timeline, run_session  # noqa: E402


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float('nan')


def measure_recovery(faults: tuple[str, ...] = ('drop_probability', 'error_probability',
                                                 'malformed_json_probability'),
                     repeats: int = 3, outage_s: float = 2.0) -> list[tuple[str, float]]:
    """Time from a fault switched off to the next Imu received, per fault and repeat, s.

    In-process intruder emulator (500 Hz, its fault knobs), the installed bridge_node as a
    process, a subscriber here.
    """
    import threading
    import time

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sgi_bridge.demo import ChildProcess, installed_executable
    from sgi_bridge.emulator import IntruderEmulator, IntruderEmulatorConfig
    from sgi_bridge.ros_conv import ImuStreamRecorder

    emulator = IntruderEmulator(IntruderEmulatorConfig(rate_hz=500, seed=5)).start()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_bridge_recovery', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    recorder = ImuStreamRecorder(node)

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    import tempfile
    log_path = Path(tempfile.mkdtemp(prefix='bench_bridge_')) / 'bridge_node.log'
    bridge = ChildProcess([installed_executable('bridge_node'), '--ros-args', '-p',
                           f'device_url:={emulator.url}'], log_path)
    pause = threading.Event()
    results: list[tuple[str, float]] = []
    try:
        deadline = time.monotonic() + 60
        while len(recorder.imu) < 500 and time.monotonic() < deadline:
            pause.wait(0.05)
        for knob in faults:
            for _ in range(repeats):
                emulator.faults.update(**{knob: 1.0})
                pause.wait(outage_s)  # the outage being measured, not a wait for a condition
                n = len(recorder.imu)
                t_off = time.monotonic()
                emulator.faults.clear()
                while len(recorder.imu) == n and time.monotonic() < t_off + 10:
                    pause.wait(0.001)
                results.append((knob, time.monotonic() - t_off))
                pause.wait(0.5)
    finally:
        bridge.stop()
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        context.try_shutdown()
        thread.join(timeout=5.0)
        emulator.stop()
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0,
                        help='measured time of the 1 kHz session, s (default 60)')
    parser.add_argument('--seconds-500', type=float, default=None,
                        help='measured time of the 500 Hz session, s (default seconds / 3)')
    parser.add_argument('--pump-commands', type=int, default=40,
                        help='pump/command round trips per session (the column counts '
                             'those the board showed within 2 s: n=0 when the bridge '
                             'refused them)')
    parser.add_argument('--phase-s', type=float, default=4.0,
                        help='length of each phase of the fault timeline, s (default 4)')
    parser.add_argument('--no-write', action='store_true', help='print only')
    ns = parser.parse_args(argv)
    seconds_500 = ns.seconds_500 if ns.seconds_500 is not None else max(ns.seconds / 3, 5.0)
    rows = []
    load_before = ' '.join(Path('/proc/loadavg').read_text().split()[:3])
    for rate_hz, seconds in ((500, seconds_500), (1000, ns.seconds)):
        result = run_session(rate_hz=rate_hz, seconds=seconds, drift_ppm=50.0, jitter_ms=2.0,
                             pump_commands=ns.pump_commands)
        s = result.stats
        print(f'{rate_hz} Hz, {seconds:g} s: {s.summary()}; CPU '
              f'{result.bridge_cpu_s_per_1000:.3f} s/1000 samples; pump round trip p50 '
              f'{_pct(result.pump_round_trips_ms, 50):.1f} ms', flush=True)
        rows.append((rate_hz, seconds, result))

    lines = [
        'Emulator: scripted rotation (released at the start of the measured window), '
        '50 ppm drift, samples read on a jittered loop (contract 1.1 timing, '
        '`--loop-jitter`), 2 ms uniform delay jitter per reply; bridge_node defaults (poll '
        '10 ms, sync 0.1 s). Latency = subscriber receive time minus the true sample time; '
        'stamp error = |Imu stamp - true sample time| (the bridge fits on the monotonic '
        'clock and maps to ROS time once at start; stamps, truth and receive times compared '
        'on the monotonic clock, with the offset the bridge reports). Targets of the '
        'issue: >= 99.9 % published, none twice, stamp error p99 < 1 ms. Published / '
        'expected counts the seqs received in the window against the seq range they span '
        '(a sample missing in between counts against the bridge).',
        '',
        '| rate | measured | received/s in the window | published / expected | missing | '
        'duplicates | '
        'stamps backwards | latency p50 / p99 | stamp error p50 / p99 / max | '
        'pump round trip p50 / p99 | bridge CPU / 1000 samples | bridge diagnostics: '
        'dropped by ring / lost on link / rejected |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for rate_hz, _seconds, r in rows:
        s = r.stats
        lat, err, trips = s.latency_ms, s.stamp_error_ms, r.pump_round_trips_ms
        d = r.bridge_diagnostics
        lines.append(
            f'| {rate_hz} Hz | {r.seconds:.1f} s | {s.unique_seqs / r.seconds:.1f} | '
            f'{s.unique_seqs} / {s.expected} ({100 * s.published_fraction:.3f} %) | '
            f'{s.missing} | {s.duplicates} | {s.stamps_not_increasing} | '
            f'{lat[0]:.2f} / {lat[1]:.2f} ms | {err[0]:.3f} / {err[1]:.3f} / {err[2]:.3f} ms | '
            f'{_pct(trips, 50):.1f} / {_pct(trips, 99):.1f} ms (n={len(trips)}) | '
            f'{r.bridge_cpu_s_per_1000:.3f} s | '
            f'{d.get("dropped by ring", "?")} / {d.get("lost on link", "?")} / '
            f'{d.get("rejected total", "?")} (whole run) |')
    recovery = measure_recovery()
    by_fault: dict[str, list[float]] = {}
    for knob, seconds in recovery:
        by_fault.setdefault(knob, []).append(seconds * 1e3)
    print('recovery ms:', by_fault, flush=True)
    lines += ['', 'Recovery (500 Hz, fault on for 2 s, then off; time until the subscriber '
              'receives the next Imu; backoff is capped at 0.5 s):', '',
              '| fault | recovery p50 / max | n |', '|---|---|---|']
    for knob, values in by_fault.items():
        lines.append(f'| {knob} = 1 | {_pct(values, 50):.0f} / {max(values):.0f} ms | '
                     f'{len(values)} |')
    timeline = run_fault_timeline(rate_hz=500, phase_s=ns.phase_s)
    lines += ['', f'Fault timeline (500 Hz, loop jitter of contract 1.1, 50 ppm drift, 2 ms '
              f'reply jitter; each phase {ns.phase_s:g} s; a sample belongs to the phase its '
              'true time falls in; valid = every sample the board took, since the ring is '
              'never damaged; bridge_node defaults):', '',
              '| phase | published / valid | stamp error p50 / p99 / max |',
              '|---|---|---|']
    for p in [*timeline.phases, timeline.healthy]:
        e = p.stamp_error_ms
        name = f'**{p.name}**' if p is timeline.healthy else p.name
        lines.append(f'| {name} | {p.published} / {p.valid} '
                     f'({100 * p.published_fraction:.2f} %) | '
                     f'{e[0]:.3f} / {e[1]:.3f} / {e[2]:.3f} ms |')
    d = timeline.bridge_diagnostics
    lines += ['', f'Whole timeline: published twice {timeline.duplicates}, stamps not '
              f'increasing {timeline.stamps_not_increasing}, samples the board took after '
              f'the last fetch before its reboot (gone with its ring, not counted) '
              f'{timeline.lost_in_reboot}; bridge diagnostics: dropped by '
              f'ring {d.get("dropped by ring", "?")}, lost on link '
              f'{d.get("lost on link", "?")}, rejected {d.get("rejected total", "?")}, '
              f'reboots seen {d.get("reboots seen", "?")}, stamps nudged '
              f'{d.get("stamps nudged", "?")}.']
    print('\n'.join(lines[-len(timeline.phases) - 6:]), flush=True)
    load_after = ' '.join(Path('/proc/loadavg').read_text().split()[:3])
    lines += ['', f'Machine load (1/5/15 min) before: {load_before}; after: {load_after}.']
    if max(float(v) for v in (load_before + ' ' + load_after).split()) > os.cpu_count():
        lines.append('The load was above the number of cores: the host was shared with other '
                     'work while measuring, and the figures (latency, CPU, the faster rate '
                     'most) show a starved host as much as the bridge.')
    markdown = '\n'.join(lines)
    print(markdown)
    if not ns.no_write:
        path = update_section('bridge', 'Bridge node: intruder HTTP -> imu/data_raw', markdown,
                              'bench/bench_bridge.py')
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
