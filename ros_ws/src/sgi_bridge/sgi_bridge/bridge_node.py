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
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy._rclpy_pybind11 import InvalidHandle, RCLError
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from sgi_common import secrets, topics
from sgi_common.control.pump_claim import (
    CLAIM_SERVICE,
    HeartbeatError,
    PumpHeartbeat,
    claim_answer,
    fully_qualified,
)
from sgi_common.firmware.mpu6050 import imu_noise_variances
from sgi_common.records import DeviceTrigger, GyroBias
from sgi_common.ros import diagnostics
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.parameters import declare, start_overrides
from sgi_common.ros.qos import topic_profile
from std_msgs.msg import Float32, String
from std_srvs.srv import SetBool, Trigger

from sgi_bridge import errors
from sgi_bridge.bridge_config import PARAMETERS, BridgeConfig
from sgi_bridge.bridge_worker import BridgeWorker
from sgi_bridge.link_state import ThrottledReporter
from sgi_bridge.pump_authority import PumpAuthority, SessionEnd, explain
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
#: How often the pump claim's heartbeat deadline is checked, s.
CLAIM_CHECK_PERIOD_S = 0.02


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
    /diagnostics; forwards pump/command (from the claiming controller only: decision 008),
    calibrate_gyro, autonomous/enable; serves pump/claim, watches controller/heartbeat."""

    def __init__(self) -> None:
        super().__init__('bridge_node')
        # A token never is a parameter (readable on the domain, on the command line).
        secrets.refuse_token_parameters(start_overrides(self), secrets.INTRUDER_TOKEN_ENV)
        # Checked at declaration like every later change: a bad start-up value stops the node.
        values = declare(self, PARAMETERS)
        token, token_source = secrets.load_token(values['token_file'],
                                                 secrets.INTRUDER_TOKEN_ENV)
        self.config = BridgeConfig.from_parameters(values, token or '')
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
        # The pump claim (decision 008): its book, guarded by a lock (three executor threads).
        self._claim_lock = threading.Lock()
        self.authority = PumpAuthority(self.config.controller_heartbeat_timeout_s)
        self._refusals = ThrottledReporter(period_s=10.0)
        self._refusals_reported = 0
        services = MutuallyExclusiveCallbackGroup()
        # Heartbeat, pump commands, the claim and its deadline in one exclusive group: a
        # heartbeat queued before a command is taken before it (creation order).
        pump_group = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, 'calibrate_gyro', self._on_calibrate,
                            callback_group=services)
        self.create_service(SetBool, 'autonomous/enable', self._on_autonomous,
                            callback_group=services)
        self.create_service(SetBool, CLAIM_SERVICE, self._on_claim, callback_group=pump_group)
        self.create_subscription(String, topics.CONTROLLER_HEARTBEAT.name, self._on_heartbeat,
                                 topic_profile(topics.CONTROLLER_HEARTBEAT),
                                 callback_group=pump_group)
        self._pump_sub = self.create_subscription(
            Float32, topics.PUMP_COMMAND.name, self._on_pump_command,
            topic_profile(topics.PUMP_COMMAND), callback_group=pump_group)
        self.create_timer(CLAIM_CHECK_PERIOD_S, self._check_claim, callback_group=pump_group)
        self._diag_timer = self.create_timer(self.config.diagnostics_period_s,
                                             self._publish_diagnostics)
        self.worker.start()
        self.get_logger().info(
            f'bridging {self.config.device_url} (token: {token_source})'
            f' -> imu/data_raw, frame {self.config.frame_id}')

    # -- parameters ------------------------------------------------------------------------
    def _apply_parameters(self, params: list[Parameter]) -> None:
        values = {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        self.config = BridgeConfig.from_parameters(values, self.config.token)
        self.worker.config = self.config
        with self._claim_lock:
            self.authority.heartbeat_timeout_s = self.config.controller_heartbeat_timeout_s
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

    # -- the pump claim (decision 008) -----------------------------------------------------
    def _pump_publishers(self) -> tuple[set[str], int]:
        """Fully qualified names of the nodes publishing pump/command, and how many
        publishers the graph lists."""
        infos = self.get_publishers_info_by_topic(self._pump_sub.topic_name)
        return {fully_qualified(i.node_namespace, i.node_name) for i in infos}, len(infos)

    def _on_claim(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        if not request.data:
            with self._claim_lock:
                end = self.authority.release('released by pump/claim false')
            self._end_session(end, error=False)
            response.success = True
            response.message = 'released; pump off' if end else 'no claim; pump off'
            if end is None:
                self.worker.pump_off()
            return response
        nodes, _ = self._pump_publishers()
        with self._claim_lock:
            session, why = self.authority.claim(time.monotonic(), nodes)
        if session is None:
            response.success, response.message = False, why
            self.get_logger().warning(f'pump claim refused: {why}')
            return response
        response.success, response.message = True, claim_answer(session)
        self.get_logger().info(f'pump claimed: session {session}')
        return response

    def _on_heartbeat(self, msg: String) -> None:
        try:
            beat = PumpHeartbeat.from_json(msg.data)
        except HeartbeatError as error:
            with self._claim_lock:
                self.authority.heartbeats_ignored += 1
            self.get_logger().warning(f'controller/heartbeat ignored: {error}',
                                      throttle_duration_sec=10.0)
            return
        with self._claim_lock:
            first = (self.authority.session is not None
                     and self.authority.session.session_id == beat.session
                     and self.authority.session.node is None)
            end = self.authority.heartbeat(beat, time.monotonic())
        if first and end is None:
            self.get_logger().info(f'pump claim session {beat.session} held by {beat.node}')
        self._end_session(end, error=False)

    def _check_claim(self) -> None:
        with self._claim_lock:
            end = self.authority.expire(time.monotonic())
        self._end_session(end, error=True)

    def _end_session(self, end: SessionEnd | None, error: bool) -> None:
        """A session ended: pump off at once (autonomous mode off first if it runs)."""
        if end is None:
            return
        self.worker.pump_off(disable_autonomous=self.worker.autonomous_enabled)
        text = (f'pump claim of {end.node or "(no heartbeat yet)"} session {end.session_id} '
                f'ended: {end.reason}; pump off')
        if error:
            self.get_logger().error(text)
        else:
            self.get_logger().info(text)

    # -- commands --------------------------------------------------------------------------
    def _on_pump_command(self, msg: Float32) -> None:
        duty = float(msg.data)
        if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
            self.get_logger().warning(f'pump/command {duty!r} ignored: must be in [0, 1]',
                                      throttle_duration_sec=10.0)
            return
        if duty == 0.0:
            # Off is never refused, whoever asks.
            with self._claim_lock:
                self.authority.judge(0.0, time.monotonic(), set(), 0, 0)
            self.worker.command_pump(0.0)
            return
        nodes, graph_writers = self._pump_publishers()
        matched = self._pump_sub.get_publisher_count()
        with self._claim_lock:
            reason = self.authority.judge(duty, time.monotonic(), nodes, graph_writers, matched)
            claimant = self.authority.session.node if self.authority.session else None
        if reason is None:
            self.worker.command_pump(duty)
            return
        line = self._refusals.report(reason, explain(reason, duty, nodes, claimant),
                                     time.monotonic())
        if line:
            self.get_logger().warning(line)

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
        if request.data:
            with self._claim_lock:
                live = self.authority.live
            if not live:
                # Arming the board's rule is actuation too: only for the claiming controller.
                with self._claim_lock:
                    self.authority.refused['autonomous_not_claimed'] += 1
                response.success = False
                response.message = ('refused: no controller holds the pump claim (the '
                                    'controller claims pump/claim at arm)')
                self.get_logger().warning(f'autonomous/enable true {response.message}')
                return response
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
                            f'deg/s, duty {c.autonomous_duty}, latch {c.autonomous_latch}, '
                            f'max_on_ms {c.autonomous_max_on_ms or "none"}'
                            if request.data else 'autonomous disarmed')
        self.get_logger().info(response.message)
        return response

    def _publish_diagnostics(self) -> None:
        snap = self.worker.snapshot()
        level, message, values = snap.level, snap.message, dict(snap.values)
        with self._claim_lock:
            authority = self.authority
            values['pump claim'] = authority.describe()
            values['pump commands accepted'] = str(authority.accepted)
            for reason in ('not_claimed', 'foreign_publisher', 'graph_unsettled',
                           'autonomous_not_claimed'):
                values[f'pump commands refused ({reason})'] = str(authority.refused[reason])
            values['pump claims refused'] = str(authority.claims_refused)
            values['pump claims expired (heartbeat)'] = str(authority.sessions_expired)
            values['controller heartbeats ignored'] = str(authority.heartbeats_ignored)
            refused = sum(authority.refused.values())
        if refused > self._refusals_reported:
            level = 'ERROR' if level == 'ERROR' else 'WARN'
            problem = (f'{refused - self._refusals_reported} pump command(s) refused since '
                       'last report (not from the claiming controller)')
            message = problem if message == 'streaming' else f'{message}; {problem}'
            self._refusals_reported = refused
        diagnostics.publish_status(
            self.diag_pub, self.get_clock().now().nanoseconds, DIAGNOSTIC_NAME, level,
            message, values,
            hardware_id=f'sgi-intruder {snap.values.get("boot_id", "")}')

    def before_shutdown(self, _executor: Executor) -> None:
        """Pump off (confirmed by the board, or its lease as the backstop), autonomous mode
        off if the bridge enabled it, then stop the HTTP worker while the context is up."""
        with self._claim_lock:
            self.authority.release('the bridge is stopping')
        self.worker.stop()

    def destroy_node(self) -> None:
        self.worker.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # Three threads: the services wait on HTTP futures while the subscription keeps going.
    return run_node(BridgeNode, args, name='bridge_node', threads=3,
                    config_errors=(errors.DeviceError,))
