"""ROS 2 node bridging the intruder board (HTTP) to topics and services; thin by design.

All HTTP runs in :class:`~sgi_bridge.bridge_worker.BridgeWorker` threads; this node only
declares parameters, publishes what the worker delivers (from the worker thread: rclpy
publishers are thread-safe) and forwards commands. Services wait on the worker's futures in
a mutually exclusive callback group of a MultiThreadedExecutor, so the executor never
blocks on HTTP. ``main`` is :func:`sgi_common.ros.node_runner.run_node`: on SIGINT/SIGTERM
the worker stops first (:meth:`BridgeNode.before_shutdown`), then the node is destroyed.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import TimeoutError as FutureTimeoutError
import functools
import math

from diagnostic_msgs.msg import DiagnosticArray
from rclpy._rclpy_pybind11 import InvalidHandle, RCLError
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from sgi_common import topics
from sgi_common.firmware.mpu6050 import imu_noise_variances
from sgi_common.records import DeviceTrigger, GyroBias
from sgi_common.ros import diagnostics
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.parameters import declare
from sgi_common.ros.qos import topic_profile
from std_msgs.msg import Float32, String
from std_srvs.srv import SetBool, Trigger

from sgi_bridge import errors
from sgi_bridge.bridge_config import PARAMETERS, BridgeConfig
from sgi_bridge.bridge_worker import BridgeWorker
from sgi_bridge.ros_conv import (
    DIAGNOSTIC_NAME,
    ImuMessageBuilder,
    TimeReferenceBuilder,
    battery_message,
)
from sgi_bridge.telemetry import ImuSample, ImuScale

#: Backlogs are published BURST_CHUNK samples at a time, BURST_PAUSE_S apart (5 k/s: a
#: Python subscriber on a loaded machine keeps up; 2 s of 1 kHz backlog take 0.4 s).
BURST_CHUNK = 50
BURST_PAUSE_S = 0.01
#: Extra time a service waits beyond the HTTP timeout(s) of its request, s.
SERVICE_MARGIN_S = 1.0


def _quiet_at_shutdown(method: Callable) -> Callable:
    """Publishing from the worker thread races with shutdown (SIGINT invalidates the context
    before destroy_node stops the worker): drop those last messages instead of raising."""

    @functools.wraps(method)
    def wrapper(self: BridgeNode, *args: object) -> None:
        try:
            method(self, *args)
        except (RCLError, InvalidHandle):
            if self.context.ok():
                raise

    return wrapper


class BridgeNode(Node):
    """Publishes imu/data_raw, battery, pump/duty, autonomous/triggered, gyro_bias,
    /diagnostics; forwards pump/command, calibrate_gyro, autonomous/enable."""

    def __init__(self) -> None:
        super().__init__('bridge_node')
        # Checked at declaration like every later change: a bad start-up value stops the node.
        self.config = BridgeConfig.from_parameters(declare(self, PARAMETERS))
        self.add_post_set_parameters_callback(self._apply_parameters)

        def publisher(msg_type: type, topic: topics.Topic):
            return self.create_publisher(msg_type, topic.name, topic_profile(topic))

        self.imu_pub = publisher(Imu, topics.IMU)
        self.time_ref_pub = publisher(TimeReference, topics.IMU_TIME_REFERENCE)
        self.battery_pub = publisher(BatteryState, topics.BATTERY)
        self.pump_pub = publisher(Float32, topics.PUMP_DUTY)
        self.triggered_pub = publisher(String, topics.AUTONOMOUS_TRIGGERED)
        self.bias_pub = publisher(String, topics.GYRO_BIAS)
        self.diag_pub = publisher(DiagnosticArray, topics.DIAGNOSTICS)
        self._imu_builder: ImuMessageBuilder | None = None
        self._imu_rate_hz: int | None = None
        self._time_ref_builder = TimeReferenceBuilder(self.config.frame_id)

        self.worker = BridgeWorker(self.config, self)
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, 'calibrate_gyro', self._on_calibrate,
                            callback_group=services)
        self.create_service(SetBool, 'autonomous/enable', self._on_autonomous,
                            callback_group=services)
        self.create_subscription(Float32, topics.PUMP_COMMAND.name, self._on_pump_command,
                                 topic_profile(topics.PUMP_COMMAND))
        self._diag_timer = self.create_timer(self.config.diagnostics_period_s,
                                             self._publish_diagnostics)
        self.worker.start()
        self.get_logger().info(
            f'bridging {self.config.device_url} (token {"set" if self.config.token else "none"})'
            f' -> imu/data_raw, frame {self.config.frame_id}')

    # -- parameters ------------------------------------------------------------------------
    def _apply_parameters(self, params: list[Parameter]) -> None:
        values = {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        self.config = BridgeConfig.from_parameters(values)
        self.worker.config = self.config
        if any(p.name == 'diagnostics_period_s' for p in params):
            self._diag_timer.cancel()
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(self.config.diagnostics_period_s,
                                                 self._publish_diagnostics)

    # -- BridgeSink (called from the worker threads) ---------------------------------------
    @_quiet_at_shutdown
    def publish_samples(self, samples: list[ImuSample], stamps_ns: list[int], scale: ImuScale,
                        boot_id: str) -> None:
        rate = self.worker.info.imu.rate_hz if self.worker.info else 1000
        if self._imu_builder is None or rate != self._imu_rate_hz:
            gyro_var, accel_var = imu_noise_variances(rate)
            self._imu_builder = ImuMessageBuilder(self.config.frame_id, gyro_var, accel_var)
            self._imu_rate_hz = rate
        build = self._imu_builder.fill
        publish = self.imu_pub.publish
        with_ref = self.config.publish_time_reference
        for index, (sample, stamp_ns) in enumerate(zip(samples, stamps_ns, strict=True)):
            if index and index % BURST_CHUNK == 0:
                # A backlog (catching up after an outage) published at once would overrun
                # the depth-1000 reliable history before subscribers read it: pace it.
                self.worker.pace(BURST_PAUSE_S)
            publish(build(sample, stamp_ns, scale))
            if with_ref:
                self.time_ref_pub.publish(self._time_ref_builder.fill(sample, stamp_ns, boot_id))

    @_quiet_at_shutdown
    def publish_state(self, battery_v: float, pump_duty: float) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if math.isfinite(battery_v):
            self.battery_pub.publish(battery_message(battery_v, now_ns, self.config.frame_id))
        self.pump_pub.publish(Float32(data=float(pump_duty)))

    @_quiet_at_shutdown
    def publish_triggered(self, record: dict) -> None:
        self.triggered_pub.publish(String(data=DeviceTrigger(**record).to_json()))
        self.get_logger().info(f'autonomous mode triggered: {record}')

    @_quiet_at_shutdown
    def publish_gyro_bias(self, record: dict) -> None:
        self.bias_pub.publish(String(data=GyroBias(**record).to_json()))

    def log(self, level: str, text: str) -> None:
        # One call site per severity: rclpy refuses a severity change at the same call site.
        logger = self.get_logger()
        if level == 'error':
            logger.error(text)
        elif level == 'warn':
            logger.warning(text)
        else:
            logger.info(text)

    # -- commands --------------------------------------------------------------------------
    def _on_pump_command(self, msg: Float32) -> None:
        duty = float(msg.data)
        future = self.worker.submit_pump(duty)
        if future.done() and future.exception() is not None:
            self.get_logger().warning(
                f'pump/command ignored: {future.exception()}', throttle_duration_sec=10.0)

    def _on_calibrate(self, request: Trigger.Request, response: Trigger.Response
                      ) -> Trigger.Response:
        rate = self.worker.info.imu.rate_hz if self.worker.info else 100
        wait_s = (self.config.request_timeout_s + 1.5 * self.config.calibration_samples / rate
                  + SERVICE_MARGIN_S)
        future = self.worker.submit_calibrate()
        try:
            bias = future.result(timeout=wait_s)
        except errors.ConflictError as exc:
            response.success = False
            response.message = 'moving' if exc.moving else str(exc)
            return response
        except errors.DeviceError as exc:
            response.success, response.message = False, str(exc)
            return response
        except FutureTimeoutError:
            response.success = False
            response.message = f'no answer from the board within {wait_s:.1f} s'
            return response
        response.success = True
        response.message = f'gyro bias counts {list(bias)}'
        self.get_logger().info(f'gyro calibrated: bias counts {list(bias)}')
        return response

    def _on_autonomous(self, request: SetBool.Request, response: SetBool.Response
                       ) -> SetBool.Response:
        wait_s = self.config.request_timeout_s + SERVICE_MARGIN_S
        future = self.worker.submit_autonomous(request.data)
        try:
            future.result(timeout=wait_s)
        except errors.DeviceError as exc:
            response.success, response.message = False, str(exc)
            return response
        except FutureTimeoutError:
            response.success = False
            response.message = f'no answer from the board within {wait_s:.1f} s'
            return response
        c = self.config
        response.success = True
        response.message = (f'autonomous armed: omega_start {c.autonomous_omega_start_dps} '
                            f'deg/s, duty {c.autonomous_duty}, latch {c.autonomous_latch}'
                            if request.data else 'autonomous disarmed')
        self.get_logger().info(response.message)
        return response

    def _publish_diagnostics(self) -> None:
        snap = self.worker.snapshot()
        diagnostics.publish_status(
            self.diag_pub, self.get_clock().now().nanoseconds, DIAGNOSTIC_NAME, snap.level,
            snap.message, snap.values,
            hardware_id=f'sgi-intruder {snap.values.get("boot_id", "")}')

    def before_shutdown(self, _executor: Executor) -> None:
        """Stop the HTTP worker while the context is up: nothing publishes after this."""
        self.worker.stop()

    def destroy_node(self) -> None:
        self.worker.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # Three threads: the services wait on HTTP futures while the subscription keeps going.
    return run_node(BridgeNode, args, name='bridge_node', threads=3,
                    config_errors=(errors.DeviceError,))
