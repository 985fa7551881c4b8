"""Executor cost per message: a plain rclpy subscription against a draining one.

One process, a publisher node and a subscriber node on a SingleThreadedExecutor; the publisher
sends bursts of ``--burst`` sensor_msgs/Imu (the bridge publishes each HTTP poll's samples as a
burst) and the subscriber's executor takes them. Reported: CPU time per message (publishing
included, the same for every mode), for a plain subscription spun with ``spin_once()``, the
same spun with ``spin_once(timeout_sec=0.1)`` (rclpy then makes a timeout timer per wait),
and ``sgi_common.ros.draining.create_draining_subscription``. Modes alternate over
``--rounds`` so that machine load affects them alike.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import update_section  # noqa: E402

MODES = ('plain', 'plain, spin_once with timeout', 'draining')


def run(burst: int, count: int, rounds: int) -> dict[str, list[float]]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu
    from sgi_common.ros.draining import create_draining_subscription

    rclpy.init()
    try:
        pub_node = rclpy.create_node('bench_draining_pub')
        sub_node = rclpy.create_node('bench_draining_sub')
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        publisher = pub_node.create_publisher(Imu, 'bench_draining', qos)
        received = [0]

        def on_message(_msg: bytes) -> None:
            received[0] += 1

        executor = SingleThreadedExecutor()
        executor.add_node(sub_node)
        sub = None
        # One subscription listens at a time, made afresh for each round and mode.
        results: dict[str, list[float]] = {mode: [] for mode in MODES}
        for _ in range(rounds):
            for mode in MODES:
                if sub is not None:
                    sub_node.destroy_subscription(sub)
                if mode == 'draining':
                    sub = create_draining_subscription(sub_node, Imu, 'bench_draining',
                                                       on_message, qos, raw=True)
                else:
                    sub = sub_node.create_subscription(Imu, 'bench_draining', on_message, qos,
                                                       raw=True)
                deadline = time.monotonic() + 10.0
                while publisher.get_subscription_count() != 1 and time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.05)
                while sub.get_publisher_count() < 1 and time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.05)
                received[0] = 0
                start = time.process_time()
                for first in range(0, count, burst):
                    for _ in range(burst):
                        publisher.publish(Imu())
                    while received[0] < first + burst:
                        if mode == 'plain, spin_once with timeout':
                            executor.spin_once(timeout_sec=0.1)
                        else:
                            executor.spin_once()
                results[mode].append((time.process_time() - start) / count * 1e6)
        executor.shutdown()
        return results
    finally:
        rclpy.try_shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--burst', type=int, default=20, help='messages per burst')
    parser.add_argument('--count', type=int, default=4000, help='messages per round and mode')
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--no-report', action='store_true')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    load = os.getloadavg()[0]
    results = run(args.burst, args.count, args.rounds)
    plain = statistics.median(results['plain'])
    rows = ['| subscription | CPU us per message (median of rounds) | min | max | vs plain |',
            '|---|---|---|---|---|']
    for mode in MODES:
        values = results[mode]
        rows.append(f'| {mode} | {statistics.median(values):.0f} | {min(values):.0f} | '
                    f'{max(values):.0f} | {statistics.median(values) / plain:.2f} |')
    body = '\n'.join([
        f'Bursts of {args.burst} sensor_msgs/Imu, {args.count} messages per round and mode, '
        f'{args.rounds} rounds, modes alternating; CPU time of the one process (publishing '
        f'included); load average {load:.1f} at the start.', '', *rows])
    print(body)
    if not args.no_report:
        update_section('draining', 'Executor cost per message: plain vs draining '
                               'subscriptions', body, 'bench/bench_draining.py')


if __name__ == '__main__':
    main()
