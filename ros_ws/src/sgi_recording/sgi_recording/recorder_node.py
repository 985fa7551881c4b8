"""recorder_node: records topics to rosbag2-compatible MCAP bags on request (no rosbag2 here).

Subscriptions are ``raw=True``: the CDR bytes are written exactly as they arrived, never
decoded. Callbacks only enqueue (bytes, receive time, publish time); one writer thread owns
the :class:`~sgi_recording.bag_writer.BagWriter`, so the executor keeps up at kHz rates.
Commands (open, close, metadata, new topic) travel through the same queue, so a stop closes
the bag after every message that arrived before it. Contract: docs/interfaces.md,
``### recorder_node``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
import importlib
import json
import math
from pathlib import Path
import queue
import socket
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from .bag_writer import (
    INFINITE_DURATION,
    LIBRARY,
    ROS_DISTRO,
    BagError,
    BagMetadataError,
    BagWriter,
)
from .msg_definitions import MessageDefinitionError

DEFAULT_TOPICS = [
    'imu/data_raw', 'battery', 'pump/duty', 'pump/command', 'autonomous/triggered',
    'gyro_bias', '/diagnostics', 'controller/trigger', 'controller/state', 'release',
    'trial/events', 'trial/metadata', 'sim/pose', 'sim/twist', 'sim/torque',
    'sim/bladder_radius', 'sim/bladder_torque', '/clock',
]
DEFAULT_EXCLUDE = ['/rosout', '/parameter_events']
LATCHED_CACHE_DEPTH = 10  # last messages kept per transient-local topic, replayed into each bag
COMMAND_TIMEOUT_S = 15.0


def _float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]


def _int_range(lo: int, hi: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=lo, to_value=hi, step=1)]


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


def metadata_record(obj: dict[str, Any]) -> tuple[str, dict[str, str]]:
    """A ``trial/metadata`` JSON object -> (record name, str->str map; nested values as JSON)."""
    name = str(obj.get('name') or 'trial_metadata')
    data = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            for k, v in obj.items()}
    return name, data


@dataclass
class _Command:
    kind: str  # 'open', 'close', 'topic', 'metadata'
    args: tuple = ()
    done: threading.Event = field(default_factory=threading.Event)
    result: Any = None
    error: str | None = None


@dataclass
class _TopicEntry:
    name: str
    type: str
    offered_qos: list[dict[str, Any]]
    latched: bool


class RecorderNode(Node):
    """Records the configured topics into one bag between ``recorder/start`` and ``stop``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder_node', **kwargs)
        self._declare_parameters()
        p = self._params
        self._queue: queue.Queue = queue.Queue(maxsize=p['queue_size'])
        self._topics: dict[str, _TopicEntry] = {}
        self._latched_topics: set[str] = set()
        self._use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._recorded_subs: dict[str, Any] = {}
        self._latched_cache: dict[str, list[tuple[bytes, int, int]]] = {}
        self._unsubscribable: set[str] = set()
        self._recording = False
        self._bag_path: str | None = None
        self._bag_counter = 0
        self._pending_metadata: list[tuple[str, dict[str, str]]] = []
        # Counters shared with the writer thread (ints: atomic enough under the GIL; read-only
        # outside the writer thread except the drop counter, which only the executor touches).
        self._written_in_bag = 0
        self._written_total = 0
        self._bytes_total = 0
        self._dropped = 0
        self._write_errors = 0
        self._discarded = 0
        self._bag_failed = False  # set by the writer thread when it abandons the open bag
        self._metadata_in_bag: list[str] = []
        self._last_error = ''
        self._first_drop_logged = False

        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST)
        self._status_pub = self.create_publisher(String, 'recorder/status', latched)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._metadata_sub = self.create_subscription(
            String, 'trial/metadata', self._on_metadata, latched)
        self.create_service(Trigger, 'recorder/start', self._on_start)
        self.create_service(Trigger, 'recorder/stop', self._on_stop)

        self._writer_thread = threading.Thread(target=self._writer_loop, name='bag-writer',
                                               daemon=True)
        self._writer_thread.start()
        self._last_status = ''
        self.create_timer(p['discovery_period_s'], self._discover)
        self.create_timer(p['status_period_s'], self._periodic_status)
        self._discover()
        self._publish_status(force=True)
        self.get_logger().info(
            f'recorder ready: {len(self._requested)} requested topics, '
            f'record_all={p["record_all"]}, output_dir={p["output_dir"]}')

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        def ro(description: str, **extra: Any) -> ParameterDescriptor:
            return ParameterDescriptor(description=description, read_only=True, **extra)

        self.declare_parameter('topics', DEFAULT_TOPICS, ro(
            'topics to record (relative names resolve in the node namespace); subscribed as '
            'soon as they appear in the graph'))
        self.declare_parameter('record_all', False, ro(
            'also record every other topic of the graph (found on the discovery timer)'))
        self.declare_parameter('exclude_topics', DEFAULT_EXCLUDE, ro(
            'topics never recorded by record_all'))
        self.declare_parameter('output_dir', 'bags', ParameterDescriptor(
            description='directory the bags are created in (created if missing)'))
        self.declare_parameter('bag_prefix', 'sgi', ParameterDescriptor(
            description='bag names are <bag_prefix>_<YYYYmmdd-HHMMSS>_<n>'))
        self.declare_parameter('flush_period_s', 0.5, ParameterDescriptor(
            description='close the open chunk and flush at least this often, s (bounds what a '
                        'crash loses); applies to the next bag',
            floating_point_range=_float_range(0.01, 10.0)))
        self.declare_parameter('chunk_size_bytes', 786432, ParameterDescriptor(
            description='MCAP chunk size before compression, bytes; applies to the next bag',
            integer_range=_int_range(4096, 64 * 1024 * 1024)))
        self.declare_parameter('queue_size', 100000, ro(
            'messages buffered between the callbacks and the writer thread; beyond: dropped',
            integer_range=_int_range(100, 10_000_000)))
        self.declare_parameter('subscription_depth', 1000, ro(
            'keep-last depth of each recording subscription, messages (0.5 s at 2 kHz)',
            integer_range=_int_range(10, 100_000)))
        self.declare_parameter('discovery_period_s', 0.5, ro(
            'period of the graph scan that subscribes to topics as they appear, s',
            floating_point_range=_float_range(0.05, 60.0)))
        self.declare_parameter('status_period_s', 1.0, ro(
            'period of recorder/status and /diagnostics, s',
            floating_point_range=_float_range(0.05, 60.0)))
        self._params = {name: self.get_parameter(name).value for name in (
            'topics', 'record_all', 'exclude_topics', 'output_dir', 'bag_prefix',
            'flush_period_s', 'chunk_size_bytes', 'queue_size', 'subscription_depth',
            'discovery_period_s', 'status_period_s')}
        self._requested = {self.resolve_topic_name(t) for t in self._params['topics'] if t}
        self._excluded = {self.resolve_topic_name(t) for t in self._params['exclude_topics']}
        self._excluded.add(self.resolve_topic_name('recorder/status'))
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        for param in params:
            value = param.value
            if param.name in ('flush_period_s',):
                if not isinstance(value, float) or not math.isfinite(value) or value <= 0:
                    return SetParametersResult(
                        successful=False, reason=f'{param.name}={value!r}: need a finite s > 0')
            elif param.name == 'chunk_size_bytes':
                if not isinstance(value, int) or value < 4096:
                    return SetParametersResult(
                        successful=False, reason=f'chunk_size_bytes={value!r}: need >= 4096')
            elif param.name in ('output_dir', 'bag_prefix'):
                if not isinstance(value, str) or not value.strip():
                    return SetParametersResult(
                        successful=False, reason=f'{param.name}={value!r}: need a non-empty str')
                if param.name == 'bag_prefix' and ('/' in value or value.startswith('.')):
                    return SetParametersResult(
                        successful=False,
                        reason=f'bag_prefix={value!r}: must be a plain name (no / or leading .)')
        for param in params:
            if param.name in self._params:
                self._params[param.name] = param.value
            if param.name == 'use_sim_time':
                self._use_sim_time = bool(param.value)
        return SetParametersResult(successful=True)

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
        entry = _TopicEntry(name, type_name, offered, latched)
        self._topics[name] = entry
        if latched:
            self._latched_topics.add(name)
        self._enqueue_command(_Command('topic', (entry,)), wait=False)

        def callback(data: bytes, info: dict, topic: str = name) -> None:
            self._on_message(topic, data, info)

        self._recorded_subs[name] = self.create_subscription(
            msg_type, name, callback, qos, raw=True)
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
        if topic in self._latched_topics:
            cache = self._latched_cache.setdefault(topic, [])
            cache.append((data, log_ns, publish_ns))
            del cache[:-LATCHED_CACHE_DEPTH]
        if not self._recording:
            return
        try:
            self._queue.put_nowait(('msg', topic, data, log_ns, publish_ns))
        except queue.Full:
            self._dropped += 1
            if not self._first_drop_logged:
                self._first_drop_logged = True
                self.get_logger().error(
                    f'writer queue full ({self._queue.maxsize}): dropping messages '
                    f'(first on {topic}); see /diagnostics for the count')

    def _on_metadata(self, msg: String) -> None:
        try:
            obj = json.loads(msg.data)
        except ValueError as err:
            self.get_logger().error(f'trial/metadata is not JSON ({err}): {msg.data[:200]!r}')
            return
        if not isinstance(obj, dict):
            self.get_logger().error(f'trial/metadata is not a JSON object: {msg.data[:200]!r}')
            return
        name, data = metadata_record(obj)
        if self._recording:
            self._enqueue_command(_Command('metadata', (name, data)), wait=False)
        else:
            # Arrived between bags (e.g. the trial condition sent before start): goes into
            # the next bag.
            self._pending_metadata.append((name, data))
        self.get_logger().info(f'metadata record {name!r} received')

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if self._recording:
            response.success = False
            response.message = f'already recording to {self._bag_path}'
            return response
        path = self._next_bag_path()
        metadata = [self._recording_info(path), *self._pending_metadata]
        cmd = _Command('open', (path, float(self._params['flush_period_s']),
                                int(self._params['chunk_size_bytes']),
                                self._latched_snapshot(), metadata))
        self._enqueue_command(cmd, wait=True)
        if cmd.error is not None:
            response.success = False
            response.message = f'cannot open bag {path}: {cmd.error}'
            self.get_logger().error(response.message)
            return response
        self._pending_metadata.clear()
        self._recording = True
        self._bag_path = str(path)
        response.success = True
        response.message = str(path)
        self.get_logger().info(f'recording to {path}')
        self._publish_status(force=True)
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        if not self._recording:
            response.success = False
            response.message = 'not recording'
            return response
        self._recording = False
        cmd = _Command('close')
        self._enqueue_command(cmd, wait=True)
        path = self._bag_path
        self._bag_path = None
        if cmd.error is not None:
            response.success = False
            response.message = f'{path}: close failed: {cmd.error}'
            self.get_logger().error(response.message)
        else:
            count = cmd.result
            response.success = True
            response.message = json.dumps({'bag': path, 'messages': count})
            self.get_logger().info(f'closed {path}: {count} messages')
        self._publish_status(force=True)
        return response

    # ------------------------------------------------------------------ helpers
    def _next_bag_path(self) -> Path:
        out = Path(self._params['output_dir']).expanduser()
        stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
        while True:
            candidate = out / f'{self._params["bag_prefix"]}_{stamp}_{self._bag_counter}'
            self._bag_counter += 1
            if not candidate.exists():
                return candidate

    def _recording_info(self, path: Path) -> tuple[str, dict[str, str]]:
        """The ``recording_info`` metadata record: who wrote the bag, how, from what."""
        return 'recording_info', {
            'name': 'recording_info',
            'writer': f'sgi_release recorder_node ({LIBRARY})',
            'host': socket.gethostname(),
            'ros_distro': ROS_DISTRO,
            'node': self.get_fully_qualified_name(),
            'bag': str(path),
            'started_utc': datetime.now(UTC).isoformat(timespec='milliseconds'),
            'parameters': json.dumps(self._params, sort_keys=True),
            'subscribed_topics': json.dumps(sorted(self._recorded_subs)),
        }

    def _latched_snapshot(self) -> list[tuple[str, bytes, int, int]]:
        return [(topic, data, log_ns, pub_ns)
                for topic, cache in self._latched_cache.items()
                for data, log_ns, pub_ns in cache]

    def _enqueue_command(self, cmd: _Command, wait: bool) -> None:
        try:
            self._queue.put(('cmd', cmd), timeout=COMMAND_TIMEOUT_S)
        except queue.Full:
            cmd.error = 'writer queue full'
            self.get_logger().error(f'writer queue full: {cmd.kind} command lost')
            return
        if wait and not cmd.done.wait(COMMAND_TIMEOUT_S):
            cmd.error = f'writer thread did not answer within {COMMAND_TIMEOUT_S} s'

    def status(self) -> dict[str, Any]:
        # A bag abandoned after a write error is not recording, whatever was requested.
        return {'recording': self._recording and not self._bag_failed, 'bag': self._bag_path,
                'messages': self._written_in_bag, 'dropped': self._dropped,
                'metadata': list(self._metadata_in_bag)}

    def _publish_status(self, force: bool = False) -> None:
        text = json.dumps(self.status())
        if force or text != self._last_status:
            self._last_status = text
            self._status_pub.publish(String(data=text))

    def _periodic_status(self) -> None:
        self._publish_status(force=True)
        level = DiagnosticStatus.OK
        message = 'recording' if self._recording else 'idle'
        if self._dropped:
            level, message = DiagnosticStatus.WARN, f'{message}; {self._dropped} dropped'
        if self._write_errors:
            level, message = DiagnosticStatus.ERROR, f'{message}; write error: {self._last_error}'
        values = {
            'recording': str(self._recording).lower(), 'bag': self._bag_path or '',
            'messages_in_bag': str(self._written_in_bag),
            'messages_written_total': str(self._written_total),
            'messages_dropped': str(self._dropped), 'bytes_written': str(self._bytes_total),
            'queue_depth': str(self._queue.qsize()), 'topics': str(len(self._recorded_subs)),
            'write_errors': str(self._write_errors),
            'messages_discarded_after_error': str(self._discarded)}
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [DiagnosticStatus(
            level=level, name=f'{self.get_name()}: recorder', message=message,
            hardware_id='sgi_release',
            values=[KeyValue(key=k, value=v) for k, v in values.items()])]
        self._diag_pub.publish(array)

    # ------------------------------------------------------------------ writer thread
    def _writer_loop(self) -> None:
        bag: BagWriter | None = None
        topics: dict[str, _TopicEntry] = {}
        in_bag: set[str] = set()  # topics the open bag has a channel for
        while True:
            try:
                item = self._queue.get(timeout=0.05)
            except queue.Empty:
                item = None
            if item is None:
                if bag is not None:
                    bag = self._guarded(bag, bag.maybe_flush)
                continue
            if item[0] == 'msg':
                _, topic, data, log_ns, pub_ns = item
                if bag is None or topic not in in_bag:
                    # The bag failed, or the topic's schema could not be built: both logged.
                    self._discarded += 1
                    continue
                bag = self._guarded(bag, bag.write, topic, data, log_ns, pub_ns)
                if bag is not None:
                    self._written_in_bag += 1
                    self._written_total += 1
                    self._bytes_total += len(data)
                continue
            cmd: _Command = item[1]
            if cmd.kind == 'stop-thread':
                if bag is not None:
                    self._close_bag(bag, cmd)
                cmd.done.set()
                return
            if cmd.kind == 'topic':
                entry = cmd.args[0]
                topics[entry.name] = entry
                if bag is not None and self._add_topic(bag, entry):
                    in_bag.add(entry.name)
            elif cmd.kind == 'open':
                bag, in_bag = self._open_bag(cmd, topics)
            elif cmd.kind == 'metadata':
                if bag is not None:
                    name, data = cmd.args
                    bag = self._guarded(bag, bag.add_metadata, name, data)
                    if bag is not None:
                        self._metadata_in_bag.append(name)
            elif cmd.kind == 'close':
                if bag is None:
                    cmd.error = self._last_error or 'no bag open'
                else:
                    self._close_bag(bag, cmd)
                    bag = None
            cmd.done.set()

    def _add_topic(self, bag: BagWriter, entry: _TopicEntry) -> bool:
        """Give the bag a channel for ``entry``; a topic whose schema fails is left out."""
        try:
            bag.add_topic(entry.name, entry.type, entry.offered_qos)
            return True
        except (MessageDefinitionError, BagMetadataError) as err:
            self.get_logger().error(f'not recording {entry.name} [{entry.type}]: {err}')
            return False

    def _open_bag(self, cmd: _Command, topics: dict[str, _TopicEntry]
                  ) -> tuple[BagWriter | None, set[str]]:
        path, flush_period_s, chunk_size, latched, metadata = cmd.args
        try:
            bag = BagWriter(path, flush_period_s=flush_period_s, chunk_size=chunk_size)
        except (BagError, OSError) as err:
            cmd.error = f'{type(err).__name__}: {err}'
            return None, set()
        try:
            in_bag = {entry.name for entry in topics.values() if self._add_topic(bag, entry)}
            for name, data in metadata:
                bag.add_metadata(name, data)
            for topic, data, log_ns, pub_ns in sorted(latched, key=lambda m: m[2]):
                if topic in in_bag:
                    bag.write(topic, data, log_ns, pub_ns)
        except (BagError, OSError) as err:
            cmd.error = f'{type(err).__name__}: {err}'
            bag.abort()
            return None, set()
        self._written_in_bag = bag.message_count
        self._written_total += bag.message_count
        self._metadata_in_bag = [name for name, _ in metadata]
        self._last_error = ''
        self._bag_failed = False
        return bag, in_bag

    def _close_bag(self, bag: BagWriter, cmd: _Command) -> None:
        try:
            summary = bag.close()
            cmd.result = summary.message_count
        except (BagError, OSError) as err:
            cmd.error = f'{type(err).__name__}: {err}'
            self._note_error(err)

    def _guarded(self, bag: BagWriter, fn: Any, *args: Any) -> BagWriter | None:
        """Run a bag operation; on failure log loudly once, count, and drop the bag."""
        try:
            fn(*args)
            return bag
        except (BagError, OSError) as err:
            self._note_error(err)
            self._bag_failed = True
            bag.abort()
            return None

    def _note_error(self, err: Exception) -> None:
        self._write_errors += 1
        self._last_error = f'{type(err).__name__}: {err}'
        if self._write_errors == 1:
            self.get_logger().error(f'bag write failed, bag abandoned: {self._last_error}')
        else:
            self.get_logger().error(f'bag write failed: {self._last_error}',
                                    throttle_duration_sec=5.0)

    def shutdown(self) -> None:
        """Close an open bag so it is readable (called on SIGINT/SIGTERM)."""
        self._recording = False
        cmd = _Command('stop-thread')
        self._enqueue_command(cmd, wait=True)
        self._writer_thread.join(timeout=COMMAND_TIMEOUT_S)
        if self._bag_path is not None:
            if cmd.error is None:
                print(f'recorder_node: closed {self._bag_path} on shutdown', flush=True)
            else:
                print(f'recorder_node: closing {self._bag_path} failed: {cmd.error}', flush=True)


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = RecorderNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
