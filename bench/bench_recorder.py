"""Recorder figures: BagWriter throughput, recorder_node keeping up at 1-3 kHz, SIGKILL loss.

(a) ``BagWriter.write`` of pre-serialized Imu messages in this process (msg/s, MB/s).
(b) The installed ``recorder_node`` as a separate process; this script publishes
    pre-serialized Imu messages at a set rate from a worker thread (bursts every 10 ms, as
    the bridge publishes a poll's batch) for a few seconds and compares what the bag holds
    with what was published (and the recorder's own drop count).
(c) SIGKILL mid-recording at 1 kHz, then ``bag_recover``: how much of the end was lost
    (ms of samples) for two flush periods.

Writes the ``recorder`` section of docs/BENCHMARKS.md.

Run: ``source scripts/env.sh && python bench/bench_recorder.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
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
from sgi_common.ros.qos import QosKind, profile  # noqa: E402
from sgi_recording.bag_reader import iter_rosbags  # noqa: E402
from sgi_recording.bag_recover import recover  # noqa: E402
from sgi_recording.bag_writer import BagWriter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402


def imu_bytes(i: int) -> bytes:
    msg = Imu()
    msg.header.stamp = Time(sec=i // 1000, nanosec=(i % 1000) * 1_000_000)
    msg.header.frame_id = 'sgi_imu'
    msg.angular_velocity.z = 0.001 * i
    return serialize_message(msg)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far, s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def index_of(msg) -> int:
    return msg.header.stamp.sec * 1000 + msg.header.stamp.nanosec // 1_000_000


def bench_writer(count: int) -> str:
    payloads = [imu_bytes(i) for i in range(1000)]
    with tempfile.TemporaryDirectory() as tmp:
        bag = BagWriter(Path(tmp) / 'w')
        bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu')
        t0 = time.perf_counter()
        for i in range(count):
            bag.write('imu/data_raw', payloads[i % 1000], 10**18 + i * 10**6)
        bag.close()
        dt = time.perf_counter() - t0
        size = bag.mcap_path.stat().st_size
    return (f'| BagWriter.write, {count} Imu (324 B), zstd chunks, incl. close | '
            f'{count / dt:,.0f} msg/s | {count * 324 / dt / 1e6:.1f} MB/s payload, file '
            f'{size / 1e6:.2f} MB |')


class Bench:
    def __init__(self) -> None:
        rclpy.init()
        self.node = rclpy.create_node('bench_recorder')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        self.pub = self.node.create_publisher(
            Imu, 'imu/data_raw', profile(QosKind.STREAM))
        self.status: dict = {}
        latched = profile(QosKind.LATCHED)
        self.node.create_subscription(String, 'recorder/status',
                                      lambda m: self.status.update(json.loads(m.data)), latched)
        self.payloads = [imu_bytes(i) for i in range(30_001)]
        self.start = self.node.create_client(Trigger, 'recorder/start')
        self.stop = self.node.create_client(Trigger, 'recorder/stop')

    def wait(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        pause = threading.Event()
        while time.monotonic() < end:
            if pred():
                return True
            pause.wait(0.01)
        return pred()

    def call(self, client) -> Trigger.Response:
        # A request sent just after discovery can be lost before the reply path matches;
        # retry (start/stop answer 'already recording'/'not recording' if it did arrive).
        for _ in range(3):
            future = client.call_async(Trigger.Request())
            if self.wait(future.done, 10):
                result = future.result()
                prefix = 'already recording to '
                if result.message.startswith(prefix):
                    result.message = result.message[len(prefix):]
                return result
            client.remove_pending_request(future)
        raise RuntimeError(f'{client.srv_name} timed out')

    def launch(self, out_dir: Path, flush_period_s: float) -> subprocess.Popen:
        exe = Path(get_package_prefix('sgi_recording')) / 'lib' / 'sgi_recording' / 'recorder_node'
        proc = subprocess.Popen(
            [str(exe), '--ros-args', '-p', f'output_dir:={out_dir}', '-p',
             'topics:=[imu/data_raw]', '-p', f'flush_period_s:={flush_period_s}'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.status.clear()
        if not (self.start.wait_for_service(timeout_sec=30)
                and self.wait(lambda: self.pub.get_subscription_count() >= 1, 30)):
            proc.kill()
            raise RuntimeError('recorder did not come up')
        return proc

    def publish(self, rate_hz: float, seconds: float, stop: threading.Event,
                published: list[int]) -> None:
        """Bursts every 10 ms from this thread; appends each published index."""
        payloads = self.payloads[:int(rate_hz * seconds) + 1]
        per_tick = max(1, int(round(rate_hz * 0.01)))
        pause = threading.Event()
        t0 = time.monotonic()
        i = 0
        while i < len(payloads) - 1 and not stop.is_set():
            for _ in range(per_tick):
                self.pub.publish(payloads[i])
                published.append(i)
                i += 1
            pause.wait(max(0.0, t0 + i / rate_hz - time.monotonic()))

    def rate_row(self, rate_hz: float, seconds: float, tmp: Path) -> str:
        proc = self.launch(tmp / f'rate{int(rate_hz)}', 0.5)
        try:
            bag = Path(self.call(self.start).message)
            published: list[int] = []
            cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
            self.publish(rate_hz, seconds, threading.Event(), published)
            # Settled: the count stops moving for 1 s.
            last = [-1, time.monotonic()]

            def settled() -> bool:
                n = self.status.get('messages', 0)
                if n != last[0]:
                    last[:] = [n, time.monotonic()]
                return time.monotonic() - last[1] > 1.0

            self.wait(settled, 30)
            cpu = (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0 - 1.0)
            dropped = self.status.get('dropped', 0)
            self.call(self.stop)
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        recorded = sum(1 for _ in iter_rosbags(bag))
        lost = len(published) - recorded
        return (f'| recorder_node at {rate_hz:,.0f} Hz for {seconds:.0f} s | '
                f'{recorded}/{len(published)} recorded ({100 * lost / len(published):.2f} % '
                f'lost) | queue drops {dropped}; recorder CPU {100 * cpu:.0f} % of a core |')

    def kill_row(self, flush_period_s: float, repeats: int, tmp: Path) -> str:
        losses = []
        for k in range(repeats):
            proc = self.launch(tmp / f'kill{flush_period_s}_{k}', flush_period_s)
            stop = threading.Event()
            try:
                bag = Path(self.call(self.start).message)
                published: list[int] = []
                worker = threading.Thread(target=self.publish,
                                          args=(1000.0, 30.0, stop, published), daemon=True)
                worker.start()
                # Kill at a moment unrelated to the flush phase: 2.0 s + k * 0.137 s.
                self.wait(lambda: False, 2.0 + 0.137 * k)
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
                last_published = published[-1]
            finally:
                stop.set()
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=10)
            worker.join()
            report = recover(bag)
            last = max(index_of(m.msg) for m in iter_rosbags(report.output))
            losses.append(last_published - last)
        return (f'| SIGKILL at 1 kHz, flush_period_s = {flush_period_s} ({repeats} kills) | '
                f'lost {min(losses)}..{max(losses)} ms of samples '
                f'(mean {sum(losses) / len(losses):.0f}) | recovered with bag_recover |')

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='publishing time per rate')
    parser.add_argument('--kills', type=int, default=3, help='SIGKILLs per flush period')
    args = parser.parse_args()
    rows = [bench_writer(50_000)]
    bench = Bench()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for rate in (1000.0, 2000.0, 3000.0):
                rows.append(bench.rate_row(rate, args.seconds, Path(tmp)))
                print(rows[-1], flush=True)
            for period in (0.5, 0.2):
                rows.append(bench.kill_row(period, args.kills, Path(tmp)))
                print(rows[-1], flush=True)
    finally:
        bench.close()
    body = '| what | result | notes |\n|---|---|---|\n' + '\n'.join(rows) + '\n'
    load = os.getloadavg()[0]
    body += ('\nPublisher: pre-serialized Imu from one Python thread in bursts every 10 ms; '
             'recorder: reliable, depth 1000, raw subscription, writer thread. Loss at the '
             'kill = samples published but not in the recovered bag (unflushed chunk plus '
             f'whatever the recorder had not received yet). Load average at the end: {load:.1f}'
             ' (the machine is shared; losses at 2-3 kHz track the load).\n')
    update_section('recorder', 'Recorder (MCAP bags)', body, 'bench/bench_recorder.py')
    print(body)


if __name__ == '__main__':
    main()
