"""Bag replay core (no rclpy): a bag as a time-ordered stream of serialized messages.

``bag_play`` (:mod:`sgi_recording.replay_node`) is a thin node over this module:

* :func:`open_replay` reads a bag's channels (topic, type, offered QoS) and applies the topic
  filters (``topics`` / ``exclude``), the remapping (``from:=to``) and the start/stop offsets
  (seconds after the bag's first log time). :meth:`ReplayBag.messages` then yields
  :class:`ReplayMessage` records - the stored CDR bytes unchanged, in log-time order (ties
  keep the file order), lazily, so a long bag is never loaded whole.
* :class:`PlaybackClock` maps wall time to bag time for a rate factor (``rate`` = bag seconds
  per wall second), with pause/resume; ``rate=None`` is "as fast as possible", where the bag
  position is simply the log time of the last message handed out.

Topic names are absolute (``/imu/data_raw``); filters and remaps accept relative names and
resolve them against ``/`` as a node in the root namespace would.

Protected topics (:func:`protected_reason`): a bag holds what drove the rig - pump
commands, the release, the magnet, the controller's records, the interlocks' inputs
(``gyro_bias``, ``recorder/status``), the trial's records, ``/diagnostics``, parameter
events. Replayed onto a live graph they would actuate it or fake its state, so they are left
out unless ``allow_actuation`` is given. A topic is protected by its output name's tail, so
neither a namespace nor a remap such as ``pump/command:=/replay/pump/command`` gets one
through (remap it to another last name, e.g. ``/replay/pump_command``, to view it).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from sgi_common import topics
import yaml

from .bag_reader import mcap_path
from .bag_writer import BagError

NS_PER_S = 1_000_000_000
CLOCK_TOPIC = topics.CLOCK.name
CLOCK_TYPE = topics.CLOCK.type_name
# Depth of the replayed volatile topics: the recorded depth (rmw reports 0 for discovered
# endpoints), but at least the interfaces' sensor depth: a replay that lags publishes bursts,
# and a reliable writer can only repair a lost sample while it is still in its history.
MIN_VOLATILE_DEPTH = 1000
# Depth of the replayed latched topics: at least the interfaces' latched depth (10), which is
# also how many latched messages the recorder replays into each new bag.
MIN_LATCHED_DEPTH = 10
# rmw enum values, for bags whose offered_qos_profiles store numbers instead of names.
_RELIABILITY_NAMES = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown'}
_DURABILITY_NAMES = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown'}


# Protected topics by the tail of their name: exact tails and whole-segment families.
PROTECTED_TAILS = ('pump/command', 'release', 'gyro_bias', 'recorder/status',
                   'trial/metadata', 'trial/events', 'autonomous/triggered', 'diagnostics',
                   'parameter_events', 'rosout')
PROTECTED_SEGMENTS = ('magnet', 'controller', 'bag_play', '_action')


def protected_reason(name: str) -> str | None:
    """Why topic ``name`` (absolute) must not be replayed onto a live graph by default, or
    None: it actuates the rig (pump, release, magnet, controller) or stands for a live node's
    state (interlock inputs, trial records, diagnostics, parameters, logs)."""
    parts = name.strip('/').split('/')
    for tail in PROTECTED_TAILS:
        n = tail.count('/') + 1
        if parts[-n:] == tail.split('/'):
            return f'{tail} actuates the rig or stands for a live node'
    for segment in PROTECTED_SEGMENTS:
        if segment in parts[:-1]:
            return f'{segment}/* actuates the rig or stands for a live node'
    return None


class ReplayError(BagError):
    """Root of the replay errors (a bag that cannot be replayed as asked)."""


class ReplayOptionError(ReplayError, ValueError):
    """A replay option out of range or malformed (the value is in the message)."""


class ReplayBagError(ReplayError):
    """A bag that cannot be read for replay (the bag and what is wrong are named)."""


def absolute_topic(name: str) -> str:
    """``imu/data_raw`` -> ``/imu/data_raw`` (a node in the root namespace resolves it so)."""
    if not isinstance(name, str) or not name.strip('/') or any(c.isspace() for c in name):
        raise ReplayOptionError(f'not a topic name: {name!r}')
    return '/' + name.strip('/')


def parse_remaps(remaps: Iterable[str]) -> dict[str, str]:
    """``['from:=to', ...]`` -> ``{'/from': '/to'}``; a malformed or repeated entry raises."""
    out: dict[str, str] = {}
    for entry in remaps:
        source, sep, target = str(entry).partition(':=')
        if not sep or not source or not target:
            raise ReplayOptionError(f'remap {entry!r} is not of the form from:=to')
        source, target = absolute_topic(source), absolute_topic(target)
        if source in out and out[source] != target:
            raise ReplayOptionError(f'remap {entry!r}: {source} is already remapped to '
                                    f'{out[source]}')
        out[source] = target
    return out


@dataclass(frozen=True)
class QosSpec:
    """The QoS a topic is republished with (names as rosbag2 stores them)."""

    reliability: str = 'reliable'
    durability: str = 'volatile'
    depth: int = MIN_VOLATILE_DEPTH

    @property
    def latched(self) -> bool:
        return self.durability == 'transient_local'


def qos_from_offered(offered: str | Sequence[Mapping[str, Any]] | None) -> QosSpec:
    """Republishing QoS from a channel's ``offered_qos_profiles`` (YAML text or a list).

    Latched (transient-local) when every offering publisher was, best-effort when any was
    (the recording shows the stream was lossy by design); depth = the largest recorded
    depth, at least :data:`MIN_LATCHED_DEPTH` / :data:`MIN_VOLATILE_DEPTH`. No profile:
    reliable, volatile.
    """
    if isinstance(offered, str):
        try:
            offered = yaml.safe_load(offered) if offered.strip() else []
        except yaml.YAMLError as err:
            raise ReplayBagError(f'offered_qos_profiles is not YAML: {offered!r} ({err})') \
                from err
    profiles = [p for p in (offered or []) if isinstance(p, Mapping)]
    if not profiles:
        return QosSpec()
    reliabilities = {_qos_name(p.get('reliability'), _RELIABILITY_NAMES) for p in profiles}
    durabilities = {_qos_name(p.get('durability'), _DURABILITY_NAMES) for p in profiles}
    depths = [int(p.get('depth') or 0) for p in profiles]
    latched = durabilities == {'transient_local'}
    depth = max(depths + [1])
    return QosSpec(
        reliability='best_effort' if 'best_effort' in reliabilities else 'reliable',
        durability='transient_local' if latched else 'volatile',
        depth=max(depth, MIN_LATCHED_DEPTH if latched else MIN_VOLATILE_DEPTH))


def _qos_name(value: Any, names: Mapping[int, str]) -> str:
    if isinstance(value, int):
        return names.get(value, 'unknown')
    return str(value or 'system_default').lower()


@dataclass(frozen=True)
class ReplayTopic:
    """One replayed topic: its name in the bag, the name it is published on, type, QoS."""

    bag_name: str
    name: str
    type: str
    qos: QosSpec
    message_count: int


@dataclass(frozen=True)
class ReplayMessage:
    """One message to republish: output topic, type, stored CDR bytes, times in ns."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class ReplayBag:
    """A bag opened for replay with its selection; :meth:`messages` streams it."""

    path: Path
    mcap_file: Path
    bag_start_ns: int
    bag_end_ns: int
    start_ns: int
    stop_ns: int
    topics: dict[str, ReplayTopic] = field(default_factory=dict)   # by output name
    excluded: dict[str, str] = field(default_factory=dict)         # bag topic -> why

    @property
    def message_count(self) -> int:
        """Messages of the selected topics in the whole bag (the offsets not applied)."""
        return sum(t.message_count for t in self.topics.values())

    def messages(self) -> Iterator[ReplayMessage]:
        """The selected messages with ``start_ns <= log time <= stop_ns``, log-time order."""
        by_bag_name = {t.bag_name: t for t in self.topics.values()}
        if not by_bag_name or self.start_ns > self.stop_ns:
            return   # nothing selected, or a start offset past the bag's end
        try:
            with open(self.mcap_file, 'rb') as stream:
                reader = make_reader(stream)
                for _schema, channel, message in reader.iter_messages(
                        topics=list(by_bag_name), starting_at=self.start_ns,
                        ending_at=self.stop_ns, log_time_order=True):
                    topic = by_bag_name[channel.topic]
                    yield ReplayMessage(topic.name, topic.type, bytes(message.data),
                                        message.log_time, message.publish_time)
        except (McapError, OSError, EOFError, ValueError) as err:
            raise ReplayBagError(f'{self.path}: cannot read its messages ({err})') from err


def open_replay(bag: Path | str, *, topics: Sequence[str] | None = None,
                exclude: Sequence[str] = (), remap: Mapping[str, str] | Sequence[str] = (),
                start_offset_s: float = 0.0, stop_offset_s: float | None = None,
                skip_clock: bool = False, allow_actuation: bool = False) -> ReplayBag:
    """Open ``bag`` (a bag directory or its ``.mcap`` file) for replay.

    ``topics``: replay only these (None: all); ``exclude``: never these. ``remap``: bag topic
    -> output topic (a mapping or ``from:=to`` strings). ``start_offset_s`` /
    ``stop_offset_s``: seconds after the bag's first log time (stop inclusive; None: to the
    end). ``skip_clock``: leave out the bag's own ``/clock`` (the player publishes one).
    A topic named in ``topics`` that the bag does not have raises, naming what it has.
    Protected topics (:func:`protected_reason`, by their output name) are left out unless
    ``allow_actuation``; one named in ``topics`` raises instead.
    """
    if not (isinstance(start_offset_s, (int, float)) and math.isfinite(start_offset_s)
            and start_offset_s >= 0):
        raise ReplayOptionError(f'start offset must be a finite number >= 0 s, got '
                                f'{start_offset_s!r}')
    if stop_offset_s is not None and not (
            isinstance(stop_offset_s, (int, float)) and math.isfinite(stop_offset_s)
            and stop_offset_s >= start_offset_s):
        raise ReplayOptionError(f'stop offset must be a finite number >= the start offset '
                                f'({start_offset_s} s), got {stop_offset_s!r}')
    remaps = parse_remaps(remap) if not isinstance(remap, Mapping) else {
        absolute_topic(k): absolute_topic(v) for k, v in remap.items()}
    wanted = None if topics is None else {absolute_topic(t) for t in topics}
    unwanted = {absolute_topic(t) for t in exclude}
    path = Path(bag)
    try:
        file = mcap_path(path)
    except BagError as err:
        raise ReplayBagError(str(err)) from err
    summary = _read_summary(path, file)
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    replay = ReplayBag(path, file, 0, 0, 0, 0)
    bag_topics = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None or channel.message_encoding != 'cdr':
            replay.excluded[channel.topic] = (
                f'not a ros2 cdr channel (encoding {channel.message_encoding!r})')
            continue
        bag_topics[channel.topic] = (schema.name, channel, counts.get(channel.id, 0))
    if wanted is not None:
        missing = sorted(wanted - set(bag_topics))
        if missing:
            raise ReplayBagError(f'{path}: no topic {", ".join(missing)} in this bag (it has '
                                 f'{", ".join(sorted(bag_topics)) or "none"})')
    unknown_remaps = sorted(set(remaps) - set(bag_topics))
    if unknown_remaps:
        raise ReplayOptionError(f'remap of {", ".join(unknown_remaps)}: no such topic in '
                                f'{path}')
    outputs: dict[str, str] = {}
    for name, (type_name, channel, count) in sorted(bag_topics.items()):
        if wanted is not None and name not in wanted:
            replay.excluded[name] = 'not in --topics'
            continue
        if name in unwanted:
            replay.excluded[name] = 'in --exclude'
            continue
        if skip_clock and name == CLOCK_TOPIC:
            replay.excluded[name] = 'the player publishes /clock itself'
            continue
        out = remaps.get(name, name)
        protected = protected_reason(out)
        if protected and not allow_actuation:
            if wanted is not None:
                raise ReplayOptionError(f'{name} is not replayed onto a live graph ('
                                        f'{protected}): add --allow-actuation to replay it')
            replay.excluded[name] = f'protected ({protected}; --allow-actuation replays it)'
            continue
        if out in outputs:
            raise ReplayOptionError(f'{outputs[out]} and {name} would both be published on '
                                    f'{out}')
        outputs[out] = name
        replay.topics[out] = ReplayTopic(
            name, out, type_name, qos_from_offered(channel.metadata.get('offered_qos_profiles')),
            count)
    if summary.statistics is None or summary.statistics.message_count == 0:
        raise ReplayBagError(f'{path}: the bag holds no messages')
    replay.bag_start_ns = summary.statistics.message_start_time
    replay.bag_end_ns = summary.statistics.message_end_time
    replay.start_ns = replay.bag_start_ns + round(start_offset_s * NS_PER_S)
    replay.stop_ns = (replay.bag_end_ns if stop_offset_s is None
                      else replay.bag_start_ns + round(stop_offset_s * NS_PER_S))
    return replay


def _read_summary(path: Path, file: Path) -> Any:
    try:
        with open(file, 'rb') as stream:
            summary = make_reader(stream).get_summary()
    except (McapError, OSError, EOFError, ValueError) as err:
        raise ReplayBagError(f'{path}: not a readable MCAP bag ({err}); if its recorder was '
                             f'killed, bag_recover salvages the complete chunks') from err
    if summary is None:
        raise ReplayBagError(f'{path}: no summary section (a bag a recorder did not close: '
                             f'run bag_recover on it first)')
    return summary


class PlaybackClock:
    """Bag time as a function of wall time: ``bag = anchor_bag + rate * (wall - anchor_wall)``.

    All times are integers in ns. ``rate`` is bag seconds per wall second (> 0, finite), or
    None for as-fast-as-possible, where :meth:`bag_time` is the position set by
    :meth:`advance_to` (the log time of the last message published). A paused clock holds
    its position; resuming re-anchors at the resume instant, so a pause costs no bag time.
    """

    def __init__(self, start_bag_ns: int, rate: float | None = 1.0, *,
                 paused: bool = True) -> None:
        if rate is not None and not (isinstance(rate, (int, float)) and math.isfinite(rate)
                                     and 0 < rate <= 1000):
            raise ReplayOptionError(f'rate must be a finite factor in (0, 1000], got {rate!r}')
        self.rate = None if rate is None else float(rate)
        self._anchor_bag_ns = int(start_bag_ns)
        self._anchor_wall_ns: int | None = None
        self._paused = paused

    @property
    def paused(self) -> bool:
        return self._paused

    def start(self, wall_ns: int) -> None:
        """Start (or resume) playing at ``wall_ns`` from the current position."""
        if self._paused:
            self._anchor_wall_ns = int(wall_ns)
            self._paused = False

    def resume(self, wall_ns: int) -> None:
        self.start(wall_ns)

    def pause(self, wall_ns: int) -> None:
        """Hold the position reached at ``wall_ns``."""
        if not self._paused:
            self._anchor_bag_ns = self.bag_time(wall_ns)
            self._paused = True

    def bag_time(self, wall_ns: int) -> int:
        """The bag time (ns) playback has reached at ``wall_ns``."""
        if self._paused or self.rate is None or self._anchor_wall_ns is None:
            return self._anchor_bag_ns
        elapsed = max(0, int(wall_ns) - self._anchor_wall_ns)
        return self._anchor_bag_ns + round(elapsed * self.rate)

    def wall_time_of(self, bag_ns: int) -> int | None:
        """When (wall ns) the bag time ``bag_ns`` is due; None while paused or as-fast."""
        if self._paused or self.rate is None or self._anchor_wall_ns is None:
            return None
        return self._anchor_wall_ns + max(0, round((int(bag_ns) - self._anchor_bag_ns)
                                                   / self.rate))

    def advance_to(self, bag_ns: int) -> None:
        """As-fast-as-possible: the position is now ``bag_ns`` (never moves backwards)."""
        if self.rate is None and bag_ns > self._anchor_bag_ns:
            self._anchor_bag_ns = int(bag_ns)


class ReplayCursor:
    """Hands out a message stream in due batches: what the player's timer publishes per tick."""

    def __init__(self, messages: Iterator[ReplayMessage]) -> None:
        self._messages = messages
        self._next: ReplayMessage | None = None
        self._done = False
        self.taken = 0
        self._pull()

    def _pull(self) -> None:
        self._next = next(self._messages, None)
        self._done = self._next is None

    @property
    def done(self) -> bool:
        """True once every message was handed out."""
        return self._done

    @property
    def next_log_time_ns(self) -> int | None:
        """Log time of the next message (None when done)."""
        return None if self._next is None else self._next.log_time_ns

    def take(self, bag_now_ns: int | None, limit: int,
             topic_limits: Mapping[str, int] | None = None) -> list[ReplayMessage]:
        """Up to ``limit`` messages with log time <= ``bag_now_ns`` (None: regardless).

        ``topic_limits`` (topic -> n) also ends the batch before a topic's n+1-th message, so
        one batch never holds more of a topic than its publisher's history keeps.
        """
        if limit < 1:
            raise ReplayOptionError(f'batch limit must be >= 1 message, got {limit!r}')
        batch: list[ReplayMessage] = []
        per_topic: dict[str, int] = {}
        while self._next is not None and len(batch) < limit and (
                bag_now_ns is None or self._next.log_time_ns <= bag_now_ns):
            topic = self._next.topic
            if topic_limits is not None and per_topic.get(topic, 0) >= topic_limits.get(
                    topic, limit):
                break
            per_topic[topic] = per_topic.get(topic, 0) + 1
            batch.append(self._next)
            self._pull()
        self.taken += len(batch)
        return batch
