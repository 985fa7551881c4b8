"""bag_play: republish a bag's messages on their topics, with the bag's timing and /clock.

Thin node over :mod:`sgi_recording.replay` (which reads, filters, remaps and schedules).
The stored CDR bytes are published unchanged (``Publisher.publish(bytes)`` is rclpy's raw
publish; nothing is deserialized). A timer drives everything (``tick_s``): each tick it
publishes the messages that are due, at most ``--batch`` of them, and ``/clock``. States:
waiting for subscribers -> paused (``--start-paused``, until ``bag_play/resume``) -> playing
-> draining (until every reliable subscriber acknowledged, at most ``--linger-s``, so the
last messages are not lost with the process) -> done (exit 0).

Timing: with ``--rate R`` a message of log time t is due at wall ``start + (t - t_start)/R``.
With ``--as-fast-as-possible`` (which waits for 1 subscriber per topic unless told
otherwise) every tick publishes the next ``--batch`` messages, a topic's share of a batch
capped at its publisher's history depth, so the bounded queue is the reliable publisher's
history (DDS resends from it to a reader that missed a sample). A subscriber *keeps up* when
it never falls further behind the player than that depth and its own history depth; one
that does loses the oldest messages, and the player does not wait for it. Pacing on DDS
acknowledgements was measured and rejected: across processes they arrive with the
heartbeat, 0.3 to 3 s after a publish here. Throttle with ``--batch`` or use a rate.

Bytes: a subscriber receives the stored CDR bytes; Fast DDS pads a raw payload with zero
bytes to a multiple of 4 (the encapsulation header unchanged; CDR readers ignore them).

``/clock`` (``--clock [HZ]``, rosgraph_msgs/Clock) carries the bag time up to which every
message has been published (so a node on ``use_sim_time`` never sees its clock run ahead of
the data), at HZ wall rate, also while waiting or paused (held at the start). The bag's own
``/clock`` is then left out. Contract: docs/interfaces.md, ``### bag_play``.

Safety on a live graph: the protected topics (``sgi_recording.replay.protected_reason``:
pump commands, the release, the magnet, the controller's records, the interlocks' inputs,
the trial's records, ``/diagnostics``) are left out unless ``--allow-actuation``. And the
player does not play at all next to a live rig: it watches the graph for
:data:`LIVE_GRAPH_DISCOVERY_S` once its subscribers are there (so the participants it is to
publish to have been discovered, under load too) and looks again right before the first
message; while a node of the rig (:data:`RIG_NODES`, in any namespace) is on the domain it
refuses - before the start and at any time during the replay - with one line and exit 2,
unless ``--allow-live-graph``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sgi_common import topics
from sgi_common.ros.diagnostics import publish_status
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.qos import topic_profile
from std_srvs.srv import Trigger

from .replay import (
    CLOCK_TOPIC,
    NS_PER_S,
    PlaybackClock,
    ReplayBag,
    ReplayCursor,
    ReplayError,
    ReplayOptionError,
    open_replay,
)

TICK_S = 0.002               # timer period, s: rclpy timers reach ~500 Hz here, not 1 kHz
DEFAULT_CLOCK_HZ = 100.0
DEFAULT_BATCH = 100           # messages per tick at most (<= a volatile topic's depth)
DEFAULT_LINGER_S = 3.0           # DDS acknowledgements come with the heartbeat, <= ~3 s
DIAGNOSTICS_PERIOD_S = 1.0
WAIT_LOG_PERIOD_S = 5.0
EXIT_BAD_INPUT = 2
EXIT_LIVE_GRAPH = 2
# Nodes of a running rig: a replay next to one is refused unless --allow-live-graph.
RIG_NODES = ('bridge_node', 'controller_node', 'release_node', 'sim_node', 'trial_runner',
             'recorder_node')
LIVE_GRAPH_DISCOVERY_S = 1.0  # wall s of discovery after the subscribers matched, before
                              # the first message is published
LIVE_GRAPH_CHECK_S = 0.5      # then the graph is looked at this often


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='bag_play', description="Republish a rosbag2 MCAP bag (the project's "
        'replacement of ros2 bag play where only the venv exists).')
    p.add_argument('bag', help='bag directory (or its .mcap file)')
    timing = p.add_mutually_exclusive_group()
    timing.add_argument('--rate', type=float, default=1.0,
                        help='bag seconds per wall second (default 1.0 = original timing)')
    timing.add_argument('--as-fast-as-possible', action='store_true',
                        help='publish as fast as the subscribers acknowledge (see docs)')
    p.add_argument('--topics', nargs='+', default=None, help='replay only these topics')
    p.add_argument('--exclude', nargs='+', default=[], help='never replay these topics')
    p.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO',
                   help='publish a bag topic under another name')
    p.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                   help="start S seconds after the bag's first log time")
    p.add_argument('--stop-offset', type=float, default=None, metavar='S',
                   help="stop after the messages logged S seconds after the bag's start")
    p.add_argument('--clock', type=float, nargs='?', const=DEFAULT_CLOCK_HZ, default=None,
                   metavar='HZ', help=f'publish /clock at HZ (default {DEFAULT_CLOCK_HZ:g}) '
                   "from the bag time; the bag's own /clock is left out")
    p.add_argument('--wait-for-subscribers', type=int, default=None, metavar='N',
                   help='start once every replayed topic has N subscribers (default 0; '
                   '1 with --as-fast-as-possible)')
    p.add_argument('--start-paused', action='store_true',
                   help='hold at the start until the bag_play/resume service is called')
    p.add_argument('--batch', type=int, default=DEFAULT_BATCH,
                   help=f'at most this many messages per tick (default {DEFAULT_BATCH})')
    p.add_argument('--linger-s', type=float, default=DEFAULT_LINGER_S,
                   help='at the end, wait at most this long (wall s) for acknowledgements')
    p.add_argument('--allow-actuation', action='store_true',
                   help='also replay the protected topics (pump/command, release, magnet/*, '
                   'controller/*, gyro_bias, recorder/status, trial/*, /diagnostics, ...), '
                   'which are left out by default: they would drive a live rig')
    p.add_argument('--allow-live-graph', action='store_true',
                   help='play even while a node of a rig (' + ', '.join(RIG_NODES) + ') is '
                   'on the domain; by default the player refuses (exit 2)')
    return p


def check_args(ns: argparse.Namespace) -> None:
    """Refuse values argparse cannot check (with the value)."""
    if ns.clock is not None and not 0.1 <= ns.clock <= 1000.0:
        raise ReplayOptionError(f'--clock must be 0.1..1000 Hz, got {ns.clock}')
    if ns.wait_for_subscribers is not None and not 0 <= ns.wait_for_subscribers <= 1000:
        raise ReplayOptionError(
            f'--wait-for-subscribers must be 0..1000, got {ns.wait_for_subscribers}')
    if not 1 <= ns.batch <= 100000:
        raise ReplayOptionError(f'--batch must be 1..100000 messages, got {ns.batch}')
    if not 0.0 <= ns.linger_s <= 600.0:
        raise ReplayOptionError(f'--linger-s must be 0..600 s, got {ns.linger_s}')


def message_class(type_name: str) -> type:
    """``sensor_msgs/msg/Imu`` -> the class (importlib: no rosidl_runtime_py here)."""
    parts = type_name.split('/')
    if len(parts) != 3:
        raise ReplayOptionError(f'not a ROS type name pkg/msg/Type: {type_name!r}')
    package, kind, name = parts
    module = importlib.import_module(f'{package}.{kind}')
    return getattr(module, name)


def qos_profile(spec: Any) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.BEST_EFFORT if spec.reliability == 'best_effort'
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.latched
                    else DurabilityPolicy.VOLATILE))


def clock_msg(ns: int) -> Clock:
    return Clock(clock=Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S))


class BagPlayNode(Node):
    """Plays one :class:`ReplayBag`; ``done`` completes with the exit code."""

    def __init__(self, replay: ReplayBag, ns: argparse.Namespace, **node_kwargs: Any) -> None:
        super().__init__('bag_play', **node_kwargs)
        self.replay = replay
        self.done = Future()
        self._fast = bool(ns.as_fast_as_possible)
        self._batch = int(ns.batch)
        self._linger_ns = round(ns.linger_s * NS_PER_S)
        self._wait_for = (ns.wait_for_subscribers if ns.wait_for_subscribers is not None
                          else (1 if self._fast else 0))
        self._playback = PlaybackClock(replay.start_ns, None if self._fast else ns.rate)
        self._cursor = ReplayCursor(replay.messages())
        self._hold_paused = bool(ns.start_paused)
        self._state = 'waiting'
        self._position_ns = replay.start_ns
        self._published = 0
        self._per_topic: dict[str, int] = {}
        self._skipped_types: dict[str, str] = {}
        self._skipped_messages = 0
        self._drain_started_ns: int | None = None
        self._play_started_ns: int | None = None
        self._last_wait_log_ns = 0
        self._allow_live = bool(getattr(ns, 'allow_live_graph', False))
        self._ready_since_ns: int | None = None  # when the subscribers were first there
        self._last_graph_check_ns = 0

        self._topic_pubs = {}
        for topic in replay.topics.values():
            try:
                msg_type = message_class(topic.type)
            except (ImportError, AttributeError, ReplayOptionError) as err:
                # A type this venv lacks: leave the topic out, say so, count its messages.
                self._skipped_types[topic.name] = f'{topic.type}: {err}'
                self.get_logger().error(f'not replaying {topic.name}: type {topic.type} '
                                        f'not available ({err})')
                continue
            self._topic_pubs[topic.name] = self.create_publisher(
                msg_type, topic.name, qos_profile(topic.qos))
        self._topic_limits = {t.name: t.qos.depth for t in replay.topics.values()}
        self._clock_pub = None
        self._clock_period_ns = 0
        self._last_clock_ns = 0
        if ns.clock is not None:
            self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC,
                                                    topic_profile(topics.CLOCK))
            self._clock_period_ns = round(NS_PER_S / ns.clock)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name,
                                               topic_profile(topics.DIAGNOSTICS))
        self.create_service(Trigger, 'bag_play/pause', self._on_pause)
        self.create_service(Trigger, 'bag_play/resume', self._on_resume)
        self.create_timer(TICK_S, self._on_tick)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        timing = 'as fast as possible' if self._fast else f'rate {ns.rate:g}'
        waiting = f', waiting for {self._wait_for} subscriber(s)' if self._wait_for else ''
        protected = sorted(name for name, why in replay.excluded.items()
                           if why.startswith('protected'))
        if protected:
            self.get_logger().warning(f'not replaying {", ".join(protected)} (protected: '
                                      '--allow-actuation replays them)')
        self.get_logger().info(
            f'bag_play ready: {replay.path}, {len(self._topic_pubs)} topics, {timing}, '
            f'{(replay.stop_ns - replay.start_ns) / NS_PER_S:.3f} s of bag'
            f'{", /clock" if self._clock_pub else ""}'
            f'{waiting}'
            f'{", paused" if self._hold_paused else ""}')

    # ---- services ---------------------------------------------------------------------------
    def _on_pause(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if self._state in ('draining', 'done'):
            response.success, response.message = False, f'nothing left to pause ({self._state})'
        elif self._state == 'playing':
            self._playback.pause(time.monotonic_ns())
            self._state = 'paused'
            response.success, response.message = True, self._where()
        else:
            self._hold_paused = True
            response.success, response.message = True, f'held at the start ({self._state})'
        return response

    def _on_resume(self, _request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        self._hold_paused = False
        if self._state == 'paused':
            self._start_playing()
        response.success = self._state in ('playing', 'waiting', 'draining', 'done')
        response.message = f'{self._state}: {self._where()}'
        return response

    def _where(self) -> str:
        return (f'{(self._position_ns - self.replay.start_ns) / NS_PER_S:.3f} s into the '
                f'replay, {self._published} messages published')

    # ---- playing ----------------------------------------------------------------------------
    def _live_rig_nodes(self, now: int, force: bool = False) -> list[str] | None:
        """The rig's nodes on the domain (None: not due for a look yet)."""
        if not force and now - self._last_graph_check_ns < LIVE_GRAPH_CHECK_S * NS_PER_S:
            return None
        self._last_graph_check_ns = now
        return sorted(f'{ns.rstrip("/")}/{name}'
                      for name, ns in self.get_node_names_and_namespaces()
                      if name in RIG_NODES)

    def _refuse_live_graph(self, now: int, force: bool = False) -> bool:
        """True (and done, exit 2) when a rig node is on the domain and that was not allowed."""
        if self._allow_live or self._state == 'done':
            return False
        live = self._live_rig_nodes(now, force)
        if not live:
            return False
        self.get_logger().error(
            f'bag_play refused: a live rig is on this domain ({", ".join(live)}); replaying '
            'onto it could fake its inputs. Use another ROS_DOMAIN_ID, or --allow-live-graph')
        self._state = 'done'
        if not self.done.done():
            self.done.set_result(EXIT_LIVE_GRAPH)
        return True

    def _on_tick(self) -> None:
        now = time.monotonic_ns()
        if self._refuse_live_graph(now):
            return
        if self._state == 'waiting' and self._subscribers_ready(now):
            if self._ready_since_ns is None:
                self._ready_since_ns = now
            discovering = not self._allow_live and \
                now - self._ready_since_ns < LIVE_GRAPH_DISCOVERY_S * NS_PER_S
            if not discovering and not self._refuse_live_graph(now, force=True):
                self._state = 'paused'
                if not self._hold_paused:
                    self._start_playing()
        if self._state == 'playing':
            self._publish_due(now)
        if self._state == 'draining':
            self._drain(now)
        self._maybe_publish_clock(now)

    def _subscribers_ready(self, now: int) -> bool:
        if self._wait_for == 0:
            return True
        short = {name: pub.get_subscription_count() for name, pub in self._topic_pubs.items()
                 if pub.get_subscription_count() < self._wait_for}
        if not short:
            return True
        if now - self._last_wait_log_ns >= WAIT_LOG_PERIOD_S * NS_PER_S:
            self._last_wait_log_ns = now
            self.get_logger().info(f'waiting for {self._wait_for} subscriber(s) on '
                                   f'{sorted(short)}')
        return False

    def _start_playing(self) -> None:
        now = time.monotonic_ns()
        self._playback.start(now)
        if self._play_started_ns is None:
            self._play_started_ns = now
        self._state = 'playing'
        self.get_logger().info(f'playing from {self._where()}')

    def _publish_due(self, now: int) -> None:
        if self._fast:
            batch = self._cursor.take(None, self._batch, self._topic_limits)
        else:
            bag_now = min(self._playback.bag_time(now), self.replay.stop_ns)
            batch = self._cursor.take(bag_now, self._batch, self._topic_limits)
        for message in batch:
            publisher = self._topic_pubs.get(message.topic)
            if publisher is None:
                self._skipped_messages += 1
                continue
            publisher.publish(message.data)
            self._published += 1
            self._per_topic[message.topic] = self._per_topic.get(message.topic, 0) + 1
        if batch:
            self._position_ns = max(self._position_ns, batch[-1].log_time_ns)
        if self._fast:
            self._playback.advance_to(self._position_ns)
        else:
            # Everything up to bag_now is out unless the batch limit held messages back.
            next_ns = self._cursor.next_log_time_ns
            if next_ns is None or next_ns > bag_now:
                self._position_ns = max(self._position_ns, bag_now)
        if self._cursor.done:
            self._state = 'draining'
            self._drain_started_ns = now

    def _all_acked(self) -> bool:
        zero = Duration(seconds=0)
        return all(pub.wait_for_all_acked(zero) for pub in self._topic_pubs.values())

    def _drain(self, now: int) -> None:
        acked = self._all_acked()
        if not acked and now - (self._drain_started_ns or now) < self._linger_ns:
            return
        self._state = 'done'
        self._maybe_publish_clock(now, force=True)
        elapsed = (now - (self._play_started_ns or now)) / NS_PER_S
        message = (f'bag_play done: {self._published} messages in {elapsed:.3f} s '
                   f'(bag span {(self._position_ns - self.replay.start_ns) / NS_PER_S:.3f} s)'
                   f'{"" if acked else ", not all acknowledged after --linger-s"}')
        if self._skipped_types:
            message += (f'; {self._skipped_messages} messages of '
                        f'{sorted(self._skipped_types)} not replayed (type not available)')
        self.get_logger().info(message)
        self._publish_diagnostics()
        if not self.done.done():
            self.done.set_result(0)

    def _maybe_publish_clock(self, now: int, force: bool = False) -> None:
        if self._clock_pub is None:
            return
        if force or now - self._last_clock_ns >= self._clock_period_ns:
            self._last_clock_ns = now
            self._clock_pub.publish(clock_msg(self._position_ns))

    def _publish_diagnostics(self) -> None:
        level = 'WARN' if self._skipped_types else 'OK'
        values = {
            'bag': str(self.replay.path), 'state': self._state,
            'published': str(self._published),
            'position_s': f'{(self._position_ns - self.replay.start_ns) / NS_PER_S:.3f}',
            'span_s': f'{(self.replay.stop_ns - self.replay.start_ns) / NS_PER_S:.3f}',
            'timing': 'as_fast_as_possible' if self._fast else f'rate {self._playback.rate:g}',
            'topics': str(len(self._topic_pubs)),
            'skipped_topics': ','.join(sorted(self._skipped_types)),
            'skipped_messages': str(self._skipped_messages),
        }
        publish_status(self._diag_pub, self.get_clock().now().to_msg(), 'sgi_release: bag_play',
                       level, f'{self._state}, {self._published} published', values,
                       hardware_id=str(self.replay.path))

    # ---- run_node hooks ---------------------------------------------------------------------
    def is_done(self) -> bool:
        return self.done.done()

    def exit_code(self) -> int:
        return int(self.done.result()) if self.done.done() else 0


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    # Our own arguments come before --ros-args: rcl would read a bare ``from:=to`` as one of
    # its (deprecated) remap rules and apply it to this node, so rcl only sees the rest.
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    ros_argv = argv[:1] + argv[split:]
    ns = build_parser().parse_args(argv[1:split])
    try:
        check_args(ns)
        replay = open_replay(ns.bag, topics=ns.topics, exclude=ns.exclude, remap=ns.remap,
                             start_offset_s=ns.start_offset, stop_offset_s=ns.stop_offset,
                             skip_clock=ns.clock is not None,
                             allow_actuation=ns.allow_actuation)
        PlaybackClock(replay.start_ns, None if ns.as_fast_as_possible else ns.rate)
    except ReplayError as err:
        print(f'bag_play: {err}', file=sys.stderr)
        return EXIT_BAD_INPUT
    return run_node(lambda: BagPlayNode(replay, ns), ros_argv, name='bag_play')


if __name__ == '__main__':
    sys.exit(main())
