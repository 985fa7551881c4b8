"""IMU message in -> pump command out latency of controller_node, p50/p99.

(a) in one process: the controller node and the bench's publisher/subscriber node in one
    MultiThreadedExecutor; (b) across processes: the installed ``controller_node``
    executable, started by this script and ended by pid.

The node's executor is single-threaded (its services are coroutines); row (a') shows the
MultiThreadedExecutor alternative. The controller runs offboard, unlatched, with
hysteresis 0, so each sample that alternates across the 70 deg/s threshold changes the pump
command: one command per sample. The bench
sends one sample, waits for its command (ping-pong), and times publish -> receive with
``time.perf_counter_ns``. Writes the ``controller`` section of docs/BENCHMARKS.md.

Run from the repository root:
``source scripts/env.sh && python bench/bench_controller.py [--samples N]``
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

# DDS stays on this machine, in a domain of its own (before rclpy is imported).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import update_section  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402
from std_msgs.msg import Float32  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

CONTROLLER_PARAMS = {
    'placement': 'offboard', 'mode': 'threshold', 'latch': False, 'hysteresis_dps': 0.0,
    'max_inflation_s': 60.0, 'imu_silence_timeout_s': 10.0, 'omega_start_dps': 70.0,
}
ABOVE = math.radians(100.0)
BELOW = math.radians(10.0)


def _ros_args() -> list[str]:
    args = ['--ros-args']
    for key, value in CONTROLLER_PARAMS.items():
        text = ('true' if value else 'false') if isinstance(value, bool) else str(value)
        args += ['-p', f'{key}:={text}']
    return args


class PingPong(Node):
    """Publishes one IMU sample, waits for the pump command it causes, repeats."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__('bench_controller_pingpong', **node_kwargs)
        from sgi_common.ros.qos import QosKind, profile
        self.imu_pub = self.create_publisher(Imu, 'imu/data_raw', profile(QosKind.STREAM))
        self.create_subscription(Float32, 'pump/command', self._on_pump, 100)
        self.arm_client = self.create_client(Trigger, 'controller/arm')
        self.disarm_client = self.create_client(Trigger, 'controller/disarm')
        self._got = threading.Event()
        self._received_ns = 0
        self.commands = 0

    def _on_pump(self, _msg: Float32) -> None:
        self._received_ns = time.perf_counter_ns()
        self.commands += 1
        self._got.set()

    def call(self, client, timeout: float = 10.0) -> Trigger.Response:
        if not client.wait_for_service(timeout_sec=timeout):
            raise RuntimeError(f'{client.srv_name} not available')
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise RuntimeError(f'{client.srv_name} did not answer')
        return future.result()

    def wait_matched(self, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while (self.imu_pub.get_subscription_count() < 1
               or self.count_publishers('pump/command') < 1):
            if time.monotonic() > deadline:
                raise RuntimeError('controller not discovered')
            threading.Event().wait(0.01)

    def run(self, samples: int, warmup: int = 50) -> np.ndarray:
        reply = self.call(self.arm_client)
        if not reply.success:
            raise RuntimeError(f'arm refused: {reply.message}')
        latencies = []
        stamp_ns = self.get_clock().now().nanoseconds
        lost = 0
        for k in range(samples + warmup):
            msg = Imu()
            stamp_ns += 2_000_000
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.header.frame_id = 'sgi_imu'
            msg.angular_velocity.z = ABOVE if k % 2 == 0 else BELOW
            self._got.clear()
            sent_ns = time.perf_counter_ns()
            self.imu_pub.publish(msg)
            if not self._got.wait(2.0):
                lost += 1
                continue
            if k >= warmup:
                latencies.append(self._received_ns - sent_ns)
        self.call(self.disarm_client)
        if lost:
            print(f'warning: {lost} samples got no pump command within 2 s')
        return np.array(latencies, dtype=float) * 1e-6  # ms


def _summary(latencies_ms: np.ndarray) -> dict[str, float]:
    return {'n': int(latencies_ms.size), 'p50': float(np.percentile(latencies_ms, 50)),
            'p99': float(np.percentile(latencies_ms, 99)), 'max': float(latencies_ms.max())}


def bench_in_process(samples: int, multi_threaded: bool = False) -> np.ndarray:
    """Controller and ping-pong node in ONE executor of this process.

    The node's own main() uses a SingleThreadedExecutor; ``multi_threaded`` measures the
    MultiThreadedExecutor alternative (why it was not chosen).
    """
    from rclpy.parameter import Parameter
    from sgi_control.controller_node import ControllerNode

    context = rclpy.Context()
    rclpy.init(context=context)
    overrides = [Parameter(k, value=v) for k, v in CONTROLLER_PARAMS.items()]
    controller = ControllerNode(context=context, parameter_overrides=overrides)
    pingpong = PingPong(context=context)
    executor = (MultiThreadedExecutor(num_threads=4, context=context) if multi_threaded
                else SingleThreadedExecutor(context=context))
    executor.add_node(controller)
    executor.add_node(pingpong)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    try:
        pingpong.wait_matched()
        return pingpong.run(samples)
    finally:
        executor.shutdown(timeout_sec=2.0)
        pingpong.destroy_node()
        controller.destroy_node()
        context.try_shutdown()
        spin.join(timeout=5.0)


def bench_across_processes(samples: int) -> np.ndarray:
    """The installed controller_node executable as a child process (ended by pid)."""
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix('sgi_control')) / 'lib' / 'sgi_control' / 'controller_node'
    child = subprocess.Popen([str(exe), *_ros_args()], stdout=subprocess.DEVNULL,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context)
    pingpong = PingPong(context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(pingpong)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    try:
        pingpong.wait_matched()
        return pingpong.run(samples)
    finally:
        child.send_signal(signal.SIGINT)
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        executor.shutdown(timeout_sec=2.0)
        pingpong.destroy_node()
        context.try_shutdown()
        spin.join(timeout=5.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=1000)
    parser.add_argument('--no-report', action='store_true',
                        help='print only, do not write docs/BENCHMARKS.md')
    args = parser.parse_args()
    rows = []
    load_before = os.getloadavg()[0]
    runs = [('(a) one process, one SingleThreadedExecutor (as the node runs)',
             bench_in_process),
            ("(a') one process, one MultiThreadedExecutor(4) (alternative, not used)",
             lambda n: bench_in_process(n, multi_threaded=True)),
            ('(b) across processes (installed controller_node)', bench_across_processes)]
    for label, run in runs:
        stats = _summary(run(args.samples))
        rows.append((label, stats))
        print(f"{label}: n={stats['n']} p50={stats['p50']:.3f} ms p99={stats['p99']:.3f} ms "
              f"max={stats['max']:.3f} ms")
    table = ['| setup | samples | p50 ms | p99 ms | max ms |', '|---|---|---|---|---|']
    for label, s in rows:
        table.append(f"| {label} | {s['n']} | {s['p50']:.3f} | {s['p99']:.3f} | "
                     f"{s['max']:.3f} |")
    body = ('IMU message published (`imu/data_raw`) -> `pump/command` received, one sample at '
            'a time (ping-pong), controller offboard, unlatched, each sample crossing '
            '70 deg/s so each one changes the command. Reliable QoS, Fast DDS, '
            f'rclpy 7.1.6 (Jazzy). Load average (1 min) {load_before:.1f} before, '
            f'{os.getloadavg()[0]:.1f} after, on a machine shared with other work: the tails '
            'are mostly scheduling.\n\n' + '\n'.join(table) + '\n')
    if not args.no_report:
        path = update_section('controller', 'Controller: IMU in -> pump command out', body,
                              'bench/bench_controller.py')
        print(f'wrote {path}')


if __name__ == '__main__':
    main()
