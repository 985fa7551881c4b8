"""Driving a recorder_node process from the test's rclpy node (services, status, a 1 kHz IMU)."""

from __future__ import annotations

import json
import threading
import time

from builtin_interfaces.msg import Time
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
from sensor_msgs.msg import Imu
from sgi_common.ros.qos import QosKind, profile
from std_msgs.msg import String
from std_srvs.srv import Trigger

LATCHED = profile(QosKind.LATCHED)
SENSOR = profile(QosKind.STREAM)


def imu_sample(i: int) -> Imu:
    msg = Imu()
    msg.header.stamp = Time(sec=100 + i // 1000, nanosec=(i % 1000) * 1_000_000)
    msg.header.frame_id = 'sgi_imu'
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.z = 0.001 * i
    msg.angular_velocity.x = -0.25 + 1e-7 * i
    msg.linear_acceleration.y = 9.81 + 1e-6 * i
    return msg


def sample_index(msg) -> int:
    """Inverse of :func:`imu_sample` from the header stamp of a decoded message."""
    return (msg.header.stamp.sec - 100) * 1000 + msg.header.stamp.nanosec // 1_000_000


class RecorderDriver:
    """Test-side handles on one recorder_node: its services, its status, publishers."""

    def __init__(self, spinning) -> None:
        self.spinning = spinning
        node = spinning.node
        self.node = node
        self.start_client = node.create_client(Trigger, 'recorder/start')
        self.stop_client = node.create_client(Trigger, 'recorder/stop')
        self.status: dict | None = None
        self._status_sub = node.create_subscription(
            String, 'recorder/status', self._on_status, LATCHED)
        self.imu_pub = node.create_publisher(Imu, 'imu/data_raw', SENSOR)
        self.published: list[tuple[int, int, int]] = []  # (index, wall ns before, after)
        self._done = threading.Event()
        self._timer = None

    def _on_status(self, msg: String) -> None:
        self.status = json.loads(msg.data)

    def wait_ready(self, timeout: float = 30.0) -> None:
        assert self.start_client.wait_for_service(timeout_sec=scaled(timeout)), 'no recorder/start'
        assert self.stop_client.wait_for_service(timeout_sec=scaled(timeout)), 'no recorder/stop'
        assert wait_until(lambda: self.status is not None, timeout), 'no recorder/status'

    def wait_subscribed(self, publisher, timeout: float = 30.0) -> None:
        assert wait_until(lambda: publisher.get_subscription_count() >= 1, timeout), \
            f'recorder never subscribed to {publisher.topic_name}'

    def call(self, client, timeout: float = 20.0) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        assert wait_until(future.done, timeout), f'{client.srv_name} did not answer'
        return future.result()

    def publish_imu(self, count: int, start: int = 0, per_tick: int = 10,
                    tick_s: float = 0.01) -> threading.Event:
        """Publish ``count`` samples at per_tick/tick_s Hz from a timer; returns a done event."""
        self._done.clear()
        state = {'next': start, 'end': start + count}

        def tick() -> None:
            for _ in range(per_tick):
                if state['next'] >= state['end']:
                    self._timer.cancel()
                    self._done.set()
                    return
                msg = imu_sample(state['next'])
                before = time.time_ns()
                self.imu_pub.publish(msg)
                self.published.append((state['next'], before, time.time_ns()))
                state['next'] += 1

        self._timer = self.node.create_timer(tick_s, tick)
        return self._done

    def stop_publishing(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
