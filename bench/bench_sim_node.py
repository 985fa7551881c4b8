"""How fast sim_node advances sim time in lockstep with the REAL controller_node, hop by hop.

For each plant (the scripted stand-in; the DEM on the small test bed), starts sim_node
(lockstep, self-release after ``--hang-s``) and controller_node (use_sim_time, acking every
sample), follows /clock, imu/data_raw and controller/ack from this process and reports wall
seconds per simulated second before the release (lockstep round trip only) and while the
plant computes, plus where the time of one round trip goes while hanging:

- sim -> controller: sim_node published the sample -> this process received it (a
  subscriber next to the controller's, so it stands for the controller's receive time);
- controller: this process received the sample -> it received the controller's ack;
- ack -> sim runner: this process received the ack -> sim_node's runner had it (ack
  delivery plus sim_node's executor and callback);
- runner wake: the runner had the ack -> it granted the next sample's turn (the worker
  thread's wake-up);
- next sample: the turn -> the next sample published (plant step, IMU model, board,
  /clock and imu/data_raw publish).

The sim side comes from sim_node's own hop log (``SGI_SIM_HOP_LOG``,
:class:`sgi_sim.runner.HopLog`); all times are ``time.monotonic``, which is system-wide.
Writes the `sim_node` section of docs/BENCHMARKS.md.

    python bench/bench_sim_node.py [--hang-s 1.0] [--no-write]
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time

TOP = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TOP / 'bench'))
SMALL_SCENE = TOP / 'tests' / 'sim_node' / 'small_scene.yaml'
HOPS = ('sim -> controller', 'controller', 'ack -> sim runner', 'runner wake', 'next sample',
        'round trip')


def _exe(package: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / 'lib' / package / name)


def _ros(package: str, name: str, params: dict) -> list[str]:
    argv = [_exe(package, name), '--ros-args']
    for key, value in params.items():
        text = ('true' if value else 'false') if isinstance(value, bool) else str(value)
        argv += ['-p', f'{key}:={text}']
    return argv


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return math.nan
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def hop_times(sim_rows: list[tuple], probe_imu: dict[int, float], probe_ack: dict[int, float],
              release_ns: int) -> dict[str, list[float]]:
    """Seconds per hop (see the module docstring) of each hanging sample whose every time is
    known; ``sim_rows``: the sim's hop log rows (stamp, published, acked, next turn)."""
    hops: dict[str, list[float]] = {name: [] for name in HOPS}
    for row, following in zip(sim_rows, sim_rows[1:], strict=False):
        stamp, published, acked, turn = row
        if stamp >= release_ns or math.isnan(acked) or math.isnan(turn):
            continue
        seen, answered = probe_imu.get(stamp), probe_ack.get(stamp)
        if seen is None or answered is None:
            continue
        for name, value in zip(HOPS, (seen - published, answered - seen, acked - answered,
                                      turn - acked, following[1] - turn,
                                      following[1] - published), strict=True):
            hops[name].append(value)
    return hops


ECHO_NODE = """
import rclpy
import rclpy.executors
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Header
rclpy.init()
node = rclpy.create_node('bench_echo')
pub = node.create_publisher(Header, 'bench/pong', 100)
node.create_subscription(Header, 'bench/ping', pub.publish, 100)
executor = SingleThreadedExecutor()
executor.add_node(node)
print('ready', flush=True)
try:
    while rclpy.ok():
        executor.spin_once()
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
"""


def bare_round_trips(n: int = 500) -> list[float]:
    """The floor: a message to a trivial echo node in another process and back, both on
    rclpy's SingleThreadedExecutor (s per round trip, this machine, this run)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Header

    echo = subprocess.Popen([sys.executable, '-c', ECHO_NODE], stdout=subprocess.PIPE,
                            text=True)
    rclpy.init()
    try:
        echo.stdout.readline()
        node = rclpy.create_node('bench_ping')
        got: list[float] = []
        node.create_subscription(Header, 'bench/pong', lambda _m: got.append(time.monotonic()),
                                 100)
        pub = node.create_publisher(Header, 'bench/ping', 100)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while (pub.get_subscription_count() == 0 or node.count_publishers('bench/pong') == 0) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        trips = []
        for _ in range(n):
            sent = time.monotonic()
            count = len(got)
            pub.publish(Header())
            while len(got) == count and time.monotonic() < deadline + 60:
                executor.spin_once(timeout_sec=0.1)
            trips.append(got[-1] - sent)
        node.destroy_node()
        return trips[10:]  # the first few pay for the matching
    finally:
        rclpy.shutdown()
        echo.send_signal(signal.SIGINT)
        echo.wait(timeout=10)


def round_trips(sim_rows: list[tuple], release_ns: int) -> list[float]:
    """Seconds from each hanging sample's publication to the next one's (sim's own log)."""
    return [following[1] - row[1] for row, following in zip(sim_rows, sim_rows[1:],
                                                              strict=False)
            if row[0] < release_ns]


def run_case(label: str, sim_params: dict, release_s: float, end_s: float,
             probe: bool = True) -> dict:
    """One sim_node + controller_node run. ``probe``: also follow imu/data_raw and the acks
    from this process (the per-hop split; a third DDS reader of each message on the same two
    cores, so the round trip is measured without it too)."""
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    from sgi_common.records import LockstepAck
    from sgi_common.ros.qos import QosKind, profile
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node('bench_sim_node')
    marks: dict[str, float] = {}
    probe_imu: dict[int, float] = {}
    probe_ack: dict[int, float] = {}
    lock = threading.Lock()
    start_sim_s = 1.0

    def on_clock(msg) -> None:
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        now = time.monotonic()
        with lock:
            marks.setdefault('first', now)
            marks.setdefault('first_t', t)
            if 'first_cpu' not in marks and procs:
                marks['first_cpu'] = [_cpu_s(proc.pid) for proc in procs]
            if t >= release_s and 'release' not in marks:
                marks['release'] = now
                marks['release_t'] = t
                marks['release_cpu'] = [_cpu_s(proc.pid) for proc in procs]
            if t >= end_s:
                marks.setdefault('end', now)

    sensor = profile(QosKind.STREAM)
    node.create_subscription(Clock, '/clock', on_clock, 100)
    if probe:
        node.create_subscription(
            Imu, 'imu/data_raw',
            lambda msg: probe_imu.setdefault(_stamp_ns(msg.header.stamp), time.monotonic()),
            sensor)
        node.create_subscription(
            String, 'controller/ack',
            lambda msg: probe_ack.setdefault(LockstepAck.from_json(msg.data).stamp_ns,
                                             time.monotonic()), 100)
    hop_file = tempfile.NamedTemporaryFile(suffix='.hops', delete=False)  # noqa: SIM115
    hop_file.close()
    log = tempfile.TemporaryFile()  # noqa: SIM115 - closed below; shown if a process dies
    procs = []
    load_before = os.getloadavg()[0]
    try:
        procs.append(subprocess.Popen(_ros('sgi_control', 'controller_node', {
            'use_sim_time': True, 'placement': 'offboard', 'bridge_node': 'sim_node'}),
            stdout=log, stderr=log))
        params = {'time_mode': 'lockstep', 'lockstep_wait_for_acker': True,
                  'sim_start_time_s': start_sim_s, 'release_at_s': release_s, **sim_params}
        procs.append(subprocess.Popen(_ros('sgi_sim', 'sim_node', params), stdout=log,
                                      stderr=log, env={**os.environ,
                                                       'SGI_SIM_HOP_LOG': hop_file.name}))
        deadline = time.monotonic() + 1200
        while time.monotonic() < deadline and 'end' not in marks:
            rclpy.spin_once(node, timeout_sec=0.1)
            dead = [proc for proc in procs if proc.poll() is not None]
            if dead:
                log.seek(0)
                tail = log.read().decode(errors='replace')[-3000:]
                raise RuntimeError(f'{label}: {dead[0].args[0]} exited with '
                                   f'{dead[0].returncode} before sim t = {end_s} s:\n{tail}')
        if 'end' not in marks:
            raise RuntimeError(f'{label}: sim t = {end_s} s not reached within the deadline')
    finally:
        for proc in reversed(procs):
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()
        node.destroy_node()
        rclpy.shutdown()
    rows = [(int(stamp), float(published), float(acked), float(turn))
            for stamp, published, acked, turn in
            (line.split() for line in Path(hop_file.name).read_text().splitlines())]
    os.unlink(hop_file.name)
    hang_sim = marks['release_t'] - marks['first_t']
    if hang_sim <= 0:
        raise RuntimeError(f'{label}: the first /clock seen ({marks["first_t"]} s) was already '
                           f'past the release ({release_s} s): nothing hanging to measure')
    rate_hz = 500
    move_sim = end_s - release_s
    return {
        'case': label,
        'hang_wall_per_sim': (marks['release'] - marks['first']) / hang_sim,
        # CPU ms per hanging sample: controller, sim (the order the processes were started).
        'cpu_ms_per_sample': [1e3 * (b - a) / (hang_sim * rate_hz) for a, b in
                              zip(marks['first_cpu'], marks['release_cpu'], strict=True)],
        'move_wall_per_sim': (marks['end'] - marks['release']) / move_sim,
        'move_sim_s': move_sim,
        'hops': hop_times(rows, probe_imu, probe_ack, round(release_s * 1e9)),
        'round_trips': round_trips(rows, round(release_s * 1e9)),
        'load': (load_before, os.getloadavg()[0]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--hang-s', type=float, default=8.0,
                    help='sim seconds hanging before the release (this process may discover '
                         'sim_node seconds after the controller did)')
    ap.add_argument('--scripted-only', action='store_true', help='skip the DEM case')
    ap.add_argument('--no-write', action='store_true',
                    help='print only; leave docs/BENCHMARKS.md alone')
    ns = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))
    release_s = 1.0 + ns.hang_s
    scripted = ('scripted, 500 Hz', {'plant': 'scripted', 'physics_duration_s': 0.6},
                release_s, release_s + 0.6)
    cases = [scripted]
    if not ns.scripted_only:
        cases.append(('DEM small bed (390 grains), 500 Hz',
                      {'plant': 'dem', 'dem.scene_file': str(SMALL_SCENE),
                       'physics_duration_s': 0.05}, release_s, release_s + 0.05))
    bare = bare_round_trips()
    plain = [run_case(*case, probe=False) for case in cases]
    rows = [run_case(*case, probe=True) for case in cases]
    lines = ['| plant | round trip p50 / p90 / p99 / max ms (hanging) | CPU ms per sample: '
             'controller / sim_node | wall s per sim s, hanging '
             '| wall s per sim s, after release | physics simulated | '
             'load avg (1 min) before / after |',
             '|---|---|---|---|---|---|---|']
    for r in plain:
        trips = r['round_trips']
        lines.append(f"| {r['case']} | " + ' / '.join(
            f'{1e3 * _percentile(trips, q):.2f}' for q in (0.5, 0.9, 0.99)) +
            f' / {1e3 * max(trips):.2f} (n={len(trips)}) | '
            + ' / '.join(f'{v:.2f}' for v in r['cpu_ms_per_sample']) +
            f" | {r['hang_wall_per_sim']:.2f} | "
            f"{r['move_wall_per_sim']:.2f} | {r['move_sim_s']:.2f} s | "
            f"{r['load'][0]:.1f} / {r['load'][1]:.1f} |")
    lines.append('| floor: one message to a trivial echo node (another process) and back, '
                 'rclpy SingleThreadedExecutor both sides | ' + ' / '.join(
                     f'{1e3 * _percentile(bare, q):.2f}' for q in (0.5, 0.9, 0.99))
                 + f' / {1e3 * max(bare):.2f} (n={len(bare)}) | | | | | |')
    hop_lines = ['| plant | hop | samples | p50 ms | p90 ms | p99 ms |',
                 '|---|---|---|---|---|---|']
    for r in rows:
        for name in HOPS:
            values = r['hops'][name]
            hop_lines.append(
                f"| {r['case']} | {name} | {len(values)} | "
                f'{1e3 * _percentile(values, 0.5):.2f} | {1e3 * _percentile(values, 0.9):.2f} | '
                f'{1e3 * _percentile(values, 0.99):.2f} |')
    text = ('sim_node in lockstep with the real controller_node (one ack per IMU sample, '
            'separate processes, 2 cores shared; the sim takes acks and pump commands on its '
            'worker thread, decision 010). Hanging: the plant is idle, the cost is the '
            'per-sample round trip (sample k published -> sample k + 1 published, from '
            "sim_node's own log, nothing else listening). After release: plant + round "
            'trip.\n\n'
            + '\n'.join(lines) + '\n\n'
            'Where one round trip goes while hanging (a second run, with this process also '
            'subscribed to imu/data_raw and the acks as a probe: a third reader on the same '
            'two cores, so these round trips are longer; bench/bench_sim_node.py docstring: '
            'each hop, measured with time.monotonic across the three processes):\n\n'
            + '\n'.join(hop_lines) + '\n')
    print(text)
    if not ns.no_write:
        from _report import update_section

        update_section('sim_node', 'Simulation node: lockstep speed', text,
                       'bench/bench_sim_node.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
