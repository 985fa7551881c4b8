"""release_node: the electromagnet of the release board, behind the interlocks.

Services ``magnet/hold`` / ``magnet/release`` / ``trial/end`` (std_srvs/Trigger), the
release instant on ``release`` (sensor_msgs/TimeReference, latched) and ``/diagnostics``.
The decisions live in :mod:`sgi_release.interlocks`; this file only wires them to ROS and
to :class:`sgi_bridge.firmware_client.ReleaseClient`. The HTTP calls run in the service
callback group (one magnet request at a time) of a multi-threaded executor, so the
subscriptions that feed the interlocks keep being served meanwhile. The parameters are
:data:`sgi_release.release_config.PARAMETERS`; ``main`` is
:func:`sgi_common.ros.node_runner.run_node`.
"""

from __future__ import annotations

import json
import threading
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import Executor
from rclpy.node import Node
from sensor_msgs.msg import Imu, TimeReference
from sgi_bridge.errors import DeviceError
from sgi_bridge.firmware_client import ReleaseClient
from sgi_common import secrets, topics
from sgi_common.cdr import CdrError, decode_time_reference
from sgi_common.records import ReleaseReply
from sgi_common.ros import diagnostics, parameters
from sgi_common.ros.draining import create_draining_subscription
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.qos import QosKind, profile, topic_profile
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sgi_release.errors import InterlockRefused
from sgi_release.interlocks import (
    InterlockConfig,
    ReleaseInterlocks,
    boot_id_of_time_reference,
    foreign_publishers,
    parse_gyro_bias,
    parse_recorder_status,
)
from sgi_release.release_config import INTERLOCK_SWITCHES, PARAMETERS

DIAG_NAME = 'sgi_release: release board'


class ReleaseNode(Node):
    """Holds and releases the intruder; refuses a release unless every interlock agrees."""

    def __init__(self) -> None:
        super().__init__('release_node')
        self._lock = threading.Lock()
        # A token never is a parameter (readable on the domain, on the command line).
        secrets.refuse_token_parameters(parameters.start_overrides(self),
                                        secrets.RELEASE_TOKEN_ENV)
        # A bad start-up value stops the node (exit 2) with the reason a later set gets.
        values = parameters.declare(self, PARAMETERS)
        self._values = values
        self._token, token_source = secrets.load_token(values['token_file'],
                                                       secrets.RELEASE_TOKEN_ENV)
        parameters.on_set_check(self, PARAMETERS, self._on_parameter_changes)
        self._interlocks = ReleaseInterlocks(self._interlock_config(values))
        self._client = self._make_client(values)
        self._boot_id: str | None = None
        self._board_error: str | None = None
        self._errors = 0
        self._refusals = 0
        self._last_refusal = ''
        self._last_release: ReleaseReply | None = None
        self._magnet_on: bool | None = None

        services = MutuallyExclusiveCallbackGroup()
        inputs = MutuallyExclusiveCallbackGroup()
        self._release_pub = self.create_publisher(TimeReference, topics.RELEASE.name,
                                                  topic_profile(topics.RELEASE))
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name,
                                               topic_profile(topics.DIAGNOSTICS))
        # Only liveness matters here: best effort, shallow, never slows the bridge.
        create_draining_subscription(self, Imu, topics.IMU.name, self._on_imu,
                                     profile(QosKind.LIVENESS), callback_group=inputs, raw=True)
        # The intruder's current boot_id, from the bridge's own per-sample record.
        create_draining_subscription(self, TimeReference, topics.IMU_TIME_REFERENCE.name,
                                     self._on_time_reference, profile(QosKind.LIVENESS),
                                     callback_group=inputs, raw=True)
        self.create_subscription(String, topics.GYRO_BIAS.name, self._on_gyro_bias,
                                 topic_profile(topics.GYRO_BIAS), callback_group=inputs)
        self.create_subscription(String, topics.RECORDER_STATUS.name, self._on_recorder_status,
                                 topic_profile(topics.RECORDER_STATUS), callback_group=inputs)
        # Each input topic and the node names that own it (read-only parameters).
        imu_owners = tuple(values['imu_publishers'])
        self._owners = {topic.name: owners for topic, owners in (
            (topics.IMU, imu_owners), (topics.IMU_TIME_REFERENCE, imu_owners),
            (topics.GYRO_BIAS, imu_owners),
            (topics.RECORDER_STATUS, tuple(values['recorder_publishers'])))}
        self.create_service(Trigger, 'magnet/hold', self._on_hold, callback_group=services)
        self.create_service(Trigger, 'magnet/release', self._on_release,
                            callback_group=services)
        self.create_service(Trigger, 'trial/end', self._on_trial_end, callback_group=services)
        self._diag_timer = self.create_timer(
            values['diagnostics_period_s'], self._on_diagnostics_timer, callback_group=services)
        self._refresh_board()
        self.get_logger().info(
            f'release node ready: board {values["device_url"]} (token: {token_source}) '
            f'(boot_id {self._boot_id or "unknown"}), interlocks '
            + ', '.join(k for k in INTERLOCK_SWITCHES if values[k]))

    # ---- parameters ------------------------------------------------------------------------
    @staticmethod
    def _interlock_config(values: dict) -> InterlockConfig:
        return InterlockConfig(
            imu_silence_timeout_s=values['imu_silence_timeout_s'],
            recorder_status_timeout_s=values['recorder_status_timeout_s'],
            require_magnet_holding=values['require_magnet_holding'],
            require_imu=values['require_imu'],
            require_gyro_calibration=values['require_gyro_calibration'],
            require_recording=values['require_recording'])

    def _make_client(self, values: dict) -> ReleaseClient:
        return ReleaseClient(values['device_url'], token=self._token,
                             timeout_s=values['request_timeout_s'], clock_ns=self._now_ns)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_parameter_changes(self, changes: dict[str, Any]) -> str | None:
        """Apply checked changes: new interlock settings, a new client for a new board."""
        values = {**self._values, **changes}
        with self._lock:
            self._values = values
            self._interlocks.config = self._interlock_config(values).validate()
            # device_url and token_file are read-only: a new client only for a new timeout.
            if 'request_timeout_s' in changes:
                self._client.close()
                self._client = self._make_client(values)
                self._boot_id = None
        return None

    # ---- inputs ----------------------------------------------------------------------------
    def _on_imu(self, _raw: bytes) -> None:
        self._interlocks.on_imu(self._now_ns())

    def _on_gyro_bias(self, msg: String) -> None:
        try:
            self._interlocks.on_gyro_bias(parse_gyro_bias(msg.data))
        except InterlockRefused as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=10.0)

    def _on_recorder_status(self, msg: String) -> None:
        self._interlocks.on_recorder_status(parse_recorder_status(msg.data), self._now_ns())

    def _on_time_reference(self, raw: bytes) -> None:
        # The bridge's record of the intruder's boot; a bias of another boot is void.
        try:
            boot_id = boot_id_of_time_reference(decode_time_reference(raw).source)
        except CdrError:
            boot_id = None
        if boot_id is not None:
            self._interlocks.on_imu_boot_id(boot_id)

    def _check_origins(self) -> None:
        """Tell the interlocks which input topics have a publisher that is not their owner."""
        for name, owners in self._owners.items():
            infos = self.get_publishers_info_by_topic(self.resolve_topic_name(name))
            foreign = foreign_publishers(
                [(i.node_namespace, i.node_name) for i in infos], owners)
            if foreign and foreign != list(self._interlocks.foreign_publishers.get(name, ())):
                self.get_logger().error(f'foreign publisher on {name}: {", ".join(foreign)} '
                                        f'(only {", ".join(owners)} count); releases refused')
            self._interlocks.on_publishers(name, foreign)

    # ---- services --------------------------------------------------------------------------
    def _on_hold(self, _request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        try:
            reply = self._client.set_magnet(True)
        except DeviceError as exc:
            return self._device_failure('hold', exc, response)
        if not reply.magnet_on:
            response.success, response.message = False, 'board replied magnet_on false'
            return response
        self._refresh_board()
        ended = self._interlocks.on_hold(self._now_ns())
        self._board_error = None
        response.success = True
        response.message = json.dumps({'magnet_on': True, 't_us': reply.t_us,
                                       'boot_id': self._boot_id, 'ended_trial': ended})
        self.get_logger().info('magnet holding' + (' (ended the running trial)' if ended else ''))
        return response

    def _on_release(self, _request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        try:
            self._check_origins()
            self._interlocks.check_release(self._now_ns())
        except InterlockRefused as exc:
            self._refusals += 1
            self._last_refusal = str(exc)
            self.get_logger().warning(f'release refused: {exc}')
            response.success, response.message = False, f'refused: {exc}'
            return response
        try:
            reply = self._client.set_magnet(False)
        except DeviceError as exc:
            return self._uncertain_release(exc, response)
        exchange = self._client.last_exchange
        # The relay opens within 2 ms of the reply: the exchange midpoint is t = 0.
        stamp_ns = (exchange.t_send_ns + exchange.t_recv_ns) // 2
        self._interlocks.on_release()
        if reply.magnet_on:
            self.get_logger().error('board acknowledged the release but reports magnet_on')
        msg = TimeReference()
        msg.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        msg.time_ref = Time(sec=reply.t_us // 1_000_000, nanosec=(reply.t_us % 1_000_000) * 1000)
        msg.source = f'sgi-release/{self._boot_id or "unknown"}'
        self._release_pub.publish(msg)
        self._last_release = ReleaseReply(stamp_ns, reply.t_us, self._boot_id,
                                          exchange.t_recv_ns - exchange.t_send_ns)
        self.get_logger().info(f'released: {self._last_release}')
        response.success, response.message = True, self._last_release.to_json()
        return response

    def _on_trial_end(self, _request: Trigger.Request, response: Trigger.Response
                      ) -> Trigger.Response:
        was = self._interlocks.end_trial()
        response.success = True
        response.message = 'trial ended' if was else 'no trial was running'
        return response

    def _uncertain_release(self, exc: DeviceError, response: Trigger.Response
                           ) -> Trigger.Response:
        # The request may have reached the board: ask it, and never allow a second release
        # of an intruder that may already be falling.
        self._device_failure('release', exc, response)
        try:
            magnet_on = self._client.info().magnet_on
        except DeviceError:
            magnet_on = None
        if magnet_on is not True:
            self._interlocks.on_release()
            response.message += (f'; magnet_on={magnet_on}: treated as released without a '
                                 't = 0 stamp (hold again before the next release)')
        return response

    def _device_failure(self, what: str, exc: DeviceError, response: Trigger.Response
                        ) -> Trigger.Response:
        self._errors += 1
        first = self._board_error is None
        self._board_error = f'{what}: {exc}'
        if first:
            self.get_logger().error(f'release board {what} failed: {exc}')
        else:
            self.get_logger().warning(f'release board {what} failed: {exc}',
                                      throttle_duration_sec=5.0)
        response.success, response.message = False, f'board error on {what}: {exc}'
        return response

    # ---- board health and diagnostics ------------------------------------------------------
    def _refresh_board(self) -> None:
        try:
            info = self._client.info()
        except DeviceError as exc:
            if self._board_error is None:
                self.get_logger().error(f'release board unreachable: {exc}')
            self._board_error = f'info: {exc}'
            return
        if self._board_error is not None:
            self.get_logger().info('release board reachable again')
        if self._boot_id is not None and info.boot_id != self._boot_id:
            self.get_logger().warning(f'release board rebooted ({self._boot_id} -> '
                                      f'{info.boot_id})')
        self._boot_id = info.boot_id
        self._board_error = None
        self._magnet_on = info.magnet_on

    def _on_diagnostics_timer(self) -> None:
        self._refresh_board()
        self._check_origins()
        locks = self._interlocks
        refusals = locks.refusals(self._now_ns())
        if self._board_error:
            level, message = diagnostics.ERROR, self._board_error
        elif refusals:
            level, message = diagnostics.OK, 'release not allowed now: ' + refusals[0].interlock
        else:
            level, message = diagnostics.OK, 'ready to release'
        values = {
            'device_url': self._values['device_url'], 'boot_id': str(self._boot_id),
            'magnet_on': str(self._magnet_on),
            'holding': str(locks.holding), 'trial_running': str(locks.trial_running),
            'releases': str(locks.releases), 'refusals': str(self._refusals),
            'last_refusal': self._last_refusal, 'board_errors': str(self._errors),
            'would_refuse': '; '.join(str(r) for r in refusals),
            'foreign_publishers': '; '.join(f'{t}: {", ".join(n)}' for t, n in sorted(
                locks.foreign_publishers.items())),
            'foreign_publisher_checks': str(locks.foreign_seen)}
        diagnostics.publish_status(self._diag_pub, self.get_clock().now().to_msg(), DIAG_NAME,
                                   level, message, values,
                                   hardware_id=f'sgi-release/{self._boot_id}')

    def close(self) -> None:
        self._client.close()

    def before_shutdown(self, _executor: Executor) -> None:
        """The spin loop has ended: close the board's HTTP connection."""
        self.close()


def main(args: list[str] | None = None) -> int:
    # Three threads: a magnet request (HTTP) never holds up the interlocks' subscriptions.
    return run_node(ReleaseNode, args, name='release_node', threads=3)


if __name__ == '__main__':
    main()
