"""recorder_node: records topics to rosbag2-compatible MCAP bags on request (no rosbag2 here).

Subscriptions are ``raw=True``: the CDR bytes are written exactly as they arrived, never
decoded. This node is wiring: it finds the topics in the graph, subscribes, stamps each
message with its log time and hands it to a
:class:`~sgi_recording.recorder_session.RecorderSession` (the queue, the writer thread, the
flush policy and the counters live there, without ROS). Contract: docs/interfaces.md,
``### recorder_node``.
"""

from __future__ import annotations

import importlib
import json
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sgi_common import topics
from sgi_common.records import RecorderStatus
from sgi_common.ros.diagnostics import publish_status
from sgi_common.ros.draining import create_draining_subscription
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.parameters import declare
from sgi_common.ros.qos import QuietEvents, topic_profile
from std_msgs.msg import String
from std_srvs.srv import Trigger

from .bag_writer import INFINITE_DURATION
from .msg_definitions import MessageDefinitionError
from .recorder_config import PARAMETERS
from .recorder_session import (
    COMMAND_TIMEOUT_S,
    MetadataRecordError,
    RecordedTopic,
    RecorderSession,
    RecorderSessionError,
    next_bag_path,
    recording_info,
)

#: Wall seconds between checks for a changed recorder/status (published only if it changed).
STATUS_CHANGE_PERIOD_S = 0.1


def _duration_dict(duration: Any) -> dict[str, int]:
    ns = int(duration.nanoseconds)
    if ns >= 2**63 - 1 or ns < 0:
        return dict(INFINITE_DURATION)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """An endpoint's QoS in the rosbag2 v9 ``offered_qos_profiles`` layout."""
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _duration_dict(qos.deadline),
        'lifespan': _duration_dict(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': _duration_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def message_class(type_name: str) -> type:
    """``pkg/msg/Type`` -> the generated Python class (rosidl_runtime_py is not available)."""
    parts = type_name.split('/')
    if len(parts) != 3:
        raise MessageDefinitionError(f'type {type_name!r} is not pkg/msg/Type')
    module = importlib.import_module(f'{parts[0]}.{parts[1]}')
    return getattr(module, parts[2])


class RecorderNode(QuietEvents, Node):
    """Records the configured topics into one bag between ``recorder/start`` and ``stop``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder_node', **kwargs)
        self._declare_parameters()
        p = self._params
        self._use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._recorded_subs: dict[str, Any] = {}
        self._unsubscribable: set[str] = set()
        self._bag_counter = 0
        self._session = RecorderSession(p['queue_size'], self.get_logger(),
                                        command_timeout_s=COMMAND_TIMEOUT_S)

        self._status_pub = self.create_publisher(
            String, topics.RECORDER_STATUS.name, topic_profile(topics.RECORDER_STATUS))
        self._diag_pub = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, topic_profile(topics.DIAGNOSTICS))
        self._metadata_sub = self.create_subscription(
            String, topics.TRIAL_METADATA.name, self._on_metadata,
            topic_profile(topics.TRIAL_METADATA))
        self.create_service(Trigger, 'recorder/start', self._on_start)
        self.create_service(Trigger, 'recorder/stop', self._on_stop)

        self._last_status = ''
        self.create_timer(p['discovery_period_s'], self._discover)
        self.create_timer(p['status_period_s'], self._periodic_status)
        # A change (a metadata record in, messages written) goes out within a tenth of a
        # wall second: the trial runner waits on these, and on sim time a status_period_s
        # timer follows sim time, which runs slower than the wall in a lockstep simulation.
        self.create_timer(STATUS_CHANGE_PERIOD_S, self._publish_status,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._discover()
        self._publish_status(force=True)
        self.get_logger().info(
            f'recorder ready: {len(self._requested)} requested topics, '
            f'record_all={p["record_all"]}, output_dir={p["output_dir"]}')

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        # The spec check refuses bad values at start and on every set, with the reason.
        self._params = declare(self, PARAMETERS)
        self._requested = {self.resolve_topic_name(t) for t in self._params['topics'] if t}
        self._excluded = {self.resolve_topic_name(t) for t in self._params['exclude_topics']}
        self._excluded.add(self.resolve_topic_name(topics.RECORDER_STATUS.name))
        self.add_post_set_parameters_callback(self._on_parameters_set)

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        """Apply accepted changes (the writable ones take effect with the next bag)."""
        for param in params:
            if param.name in self._params:
                self._params[param.name] = param.value
            if param.name == 'use_sim_time':
                self._use_sim_time = bool(param.value)

    # ------------------------------------------------------------------ discovery
    def _wanted(self, name: str) -> bool:
        if name in self._requested:
            return True
        return bool(self._params['record_all']) and name not in self._excluded

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._recorded_subs or name in self._unsubscribable:
                continue
            if not self._wanted(name) or not types:
                continue
            self._subscribe(name, types[0])

    def _subscribe(self, name: str, type_name: str) -> None:
        try:
            msg_type = message_class(type_name)
        except (ImportError, AttributeError, MessageDefinitionError) as err:
            self._unsubscribable.add(name)
            self.get_logger().error(f'cannot record {name}: type {type_name} unavailable ({err})')
            return
        publishers = self.get_publishers_info_by_topic(name)
        if not publishers:
            # Only subscribers so far (or the endpoint info lags the name): the durability
            # to request is unknown, so decide on a later scan, once a publisher shows.
            return
        offered = [qos_to_dict(info.qos_profile) for info in publishers]
        # Like rosbag2: request transient-local only if every publisher offers it, so the
        # subscription matches all of them and still receives latched state.
        latched = all(
            info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for info in publishers)
        qos = QoSProfile(
            depth=self._params['subscription_depth'], reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            history=HistoryPolicy.KEEP_LAST)
        if not all(
                info.qos_profile.reliability == ReliabilityPolicy.RELIABLE for info in publishers):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        self._session.add_topic(RecordedTopic(name, type_name, offered, latched))

        def callback(data: bytes, info: dict, topic: str = name) -> None:
            self._on_message(topic, data, info)

        # Draining: a burst is taken in one callback, a quarter to a third of the cost per
        # message (sgi_common.ros.draining), which is what keeps a 1 kHz recorder up on 2 cores.
        self._recorded_subs[name] = create_draining_subscription(
            self, msg_type, name, callback, qos, raw=True, with_info=True)
        self.get_logger().info(
            f'recording {name} [{type_name}]{" (latched)" if latched else ""}')

    # ------------------------------------------------------------------ callbacks
    def _on_message(self, topic: str, data: bytes, info: dict) -> None:
        # Hot path (kHz): no parameter lookups, no logging, one queue put.
        publish_ns = info['source_timestamp']
        log_ns = info['received_timestamp'] or time.time_ns()
        if self._use_sim_time:
            # Simulation: the log time is /clock time, once a /clock has arrived (0 before).
            log_ns = self.get_clock().now().nanoseconds or log_ns
        self._session.offer(topic, data, log_ns, publish_ns)

    def _on_metadata(self, msg: String) -> None:
        try:
            name = self._session.add_metadata_text(msg.data)
        except MetadataRecordError as err:
            # Counted (metadata_rejected on /diagnostics); a deeply nested or huge record
            # killed the node here before.
            self.get_logger().error(f'{err} (refused)', throttle_duration_sec=5.0)
            return
        self.get_logger().info(f'metadata record {name!r} received')
        self._publish_status(force=True)

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if self._session.active:
            response.success = False
            response.message = f'already recording to {self._session.bag_path}'
            return response
        path, self._bag_counter = next_bag_path(
            self._params['output_dir'], self._params['bag_prefix'], self._bag_counter)
        info = recording_info(path, self.get_fully_qualified_name(), self._params,
                              self._recorded_subs)
        try:
            self._session.start(path, float(self._params['flush_period_s']),
                                int(self._params['chunk_size_bytes']), [info])
        except RecorderSessionError as err:
            response.success = False
            response.message = str(err)
            self.get_logger().error(response.message)
            return response
        response.success = True
        response.message = str(path)
        self.get_logger().info(f'recording to {path}')
        self._publish_status(force=True)
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        if not self._session.active:
            response.success = False
            response.message = 'not recording'
            return response
        path = self._session.bag_path
        try:
            count = self._session.stop()
        except RecorderSessionError as err:
            response.success = False
            response.message = str(err)
            self.get_logger().error(response.message)
        else:
            response.success = True
            response.message = json.dumps({'bag': path, 'messages': count})
            self.get_logger().info(f'closed {path}: {count} messages')
        self._publish_status(force=True)
        return response

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        return self._session.status()

    def _publish_status(self, force: bool = False) -> None:
        text = RecorderStatus(**self.status()).to_json()
        if force or text != self._last_status:
            self._last_status = text
            self._status_pub.publish(String(data=text))

    def _periodic_status(self) -> None:
        self._publish_status(force=True)
        level, message = self._session.health()
        publish_status(self._diag_pub, self.get_clock().now().to_msg(),
                       f'{self.get_name()}: recorder', level, message,
                       self._session.diagnostic_values(), hardware_id='sgi_release')

    def shutdown(self) -> None:
        """Close an open bag so it is readable (on SIGINT/SIGTERM; a second call does nothing)."""
        try:
            path = self._session.shutdown()
        except RecorderSessionError as err:
            print(f'recorder_node: closing failed: {err}', flush=True)
            return
        if path is not None:
            print(f'recorder_node: closed {path} on shutdown', flush=True)

    def destroy_node(self) -> None:
        # Always runs on the way out (also when the context was shut down from outside).
        if hasattr(self, '_session'):
            self.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args, name='recorder_node')


if __name__ == '__main__':
    sys.exit(main())
