"""bag_play figures: timing fidelity at rate 1 and 2, and as-fast-as-possible throughput.

A bag written by ``BagWriter`` (1 kHz pre-serialized Imu for ``--seconds``, log time = stamp)
is replayed by the installed ``bag_play`` as a separate process into a raw subscriber in
this process (reliable, depth 100000). Reported per mode: messages received / in the bag,
wall span, and for timed modes the lateness of each message against the bag's schedule
(receive time - first receive - (log time - first log time) / rate), p50/p99/max.

Writes the ``replay`` section of docs/BENCHMARKS.md.

Run: ``source scripts/env.sh && python bench/bench_replay.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

# DDS stays on this machine, in a domain of its own (before rclpy is imported).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import update_section  # noqa: E402
from ament_index_python.packages import get_package_prefix  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402
from sgi_common.cdr import header_stamp_ns  # noqa: E402
from sgi_common.ros.qos import QosKind, profile  # noqa: E402
from sgi_recording.bag_writer import BagWriter  # noqa: E402

NS_PER_S = 1_000_000_000
T0_NS = 1_700_000_000 * NS_PER_S


def write_bag(path: Path, seconds: float, rate_hz: int = 1000) -> int:
    count = int(seconds * rate_hz)
    period = NS_PER_S // rate_hz
    with BagWriter(path) as bag:
        bag.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu')
        for i in range(count):
            t = T0_NS + i * period
            msg = Imu()
            msg.header.stamp = Time(sec=t // NS_PER_S, nanosec=t % NS_PER_S)
            msg.header.frame_id = 'sgi_imu'
            bag.write('/imu/data_raw', serialize_message(msg), t)
    return count


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float('nan')


def run_mode(node, bag: Path, count: int, args: list[str], rate: float | None) -> dict:
    received: list[tuple[int, int]] = []   # (receive monotonic ns, stamp ns)
    lock = threading.Lock()

    def on_message(data: bytes) -> None:
        now = time.monotonic_ns()
        with lock:
            received.append((now, header_stamp_ns(data)))

    sub = node.create_subscription(Imu, '/imu/data_raw', on_message,
                                   profile(QosKind.STREAM, depth=100000), raw=True)
    exe = Path(get_package_prefix('sgi_recording')) / 'lib' / 'sgi_recording' / 'bag_play'
    proc = subprocess.run([str(exe), str(bag), '--wait-for-subscribers', '1', *args],
                          capture_output=True, text=True, timeout=600)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        with lock:
            if len(received) >= count:
                break
        threading.Event().wait(0.05)
    node.destroy_subscription(sub)
    with lock:
        got = list(received)
    out = {'mode': ' '.join(args) or 'rate 1', 'received': len(got), 'in_bag': count,
           'exit': proc.returncode,
           'span_s': (got[-1][0] - got[0][0]) / NS_PER_S if len(got) > 1 else 0.0}
    if rate is not None and got:
        late = [((r - got[0][0]) - (s - got[0][1]) / rate) / 1e6 for r, s in got]
        out.update(p50_ms=percentile(late, 0.5), p99_ms=percentile(late, 0.99),
                   max_ms=max(late))
    else:
        out['msg_per_s'] = len(got) / out['span_s'] if out['span_s'] else float('nan')
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='bag length, s (1 kHz)')
    ns = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node('bench_replay')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    results = []
    load_before = os.getloadavg()[0]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            bag = Path(tmp) / 'bench_bag'
            count = write_bag(bag, ns.seconds)
            for args, rate in (([], 1.0), (['--rate', '2'], 2.0),
                               (['--as-fast-as-possible'], None)):
                results.append(run_mode(node, bag, count, args, rate))
                print(results[-1], flush=True)
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown()
    rows = ['| mode | received / in bag | wall span s | lateness p50 / p99 / max ms | msg/s |',
            '|---|---|---|---|---|']
    for r in results:
        late = (f'{r["p50_ms"]:.2f} / {r["p99_ms"]:.2f} / {r["max_ms"]:.2f}'
                if 'p50_ms' in r else '-')
        rate = f'{r["msg_per_s"]:.0f}' if 'msg_per_s' in r else '-'
        rows.append(f'| `{r["mode"]}` | {r["received"]} / {r["in_bag"]} | '
                    f'{r["span_s"]:.2f} | {late} | {rate} |')
    body = (f'{ns.seconds:g} s of 1 kHz `sensor_msgs/Imu` (written by `BagWriter`), replayed '
            'by `bag_play` (its own process) into one raw subscriber in the benchmark '
            f'process. Load average (1 min) at the start: {load_before:.1f} on '
            f'{os.cpu_count()} cores (shared machine).\n\n' + '\n'.join(rows) + '\n\n'
            'Lateness: receive time against the bag schedule from the first message; it '
            'grows when the 2 ms timer falls behind (the order is kept, /clock never runs '
            'ahead of the data).')
    path = update_section('replay', 'bag_play (replay)', body, 'bench/bench_replay.py')
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
