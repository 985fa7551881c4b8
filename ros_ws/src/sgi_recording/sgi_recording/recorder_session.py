"""The recorder's writer-thread session, without ROS: a queue, one writer thread, one bag.

The producer side (a subscription callback, a test) calls :meth:`RecorderSession.offer`
with the serialized bytes and the two times; that is one queue put, nothing else, so a
callback keeps up at kHz rates. One writer thread owns the
:class:`~sgi_recording.bag_writer.BagWriter`. Commands (open, close, metadata, new topic)
travel through the same queue as the messages, so a stop closes the bag after every message
that was offered before it.

Flush policy: the writer closes the open chunk at least every ``flush_period_s`` (the bag
writer does it on a write; this thread calls ``maybe_flush`` whenever the queue has been
empty for ``idle_poll_s``), which bounds what a crash loses.

Failures: a start, stop or shutdown that fails raises a :class:`RecorderSessionError`
subclass whose message names the bag and the reason. A write that fails while recording
cannot raise to anyone (it happens on the writer thread), so the session abandons the bag,
logs the first failure loudly (later ones at most every ``ERROR_LOG_PERIOD_S``), and counts:
``write_errors``, and ``discarded`` for the messages that arrive for the abandoned bag.
``dropped`` counts the messages refused because the queue was full. If the writer thread
itself dies (an error no bag operation is expected to raise), the session says so instead
of pretending to record: the open bag is closed if possible (else left for
``bag_recover``), every waiting command is answered, later starts are refused, and
:meth:`RecorderSession.status` reports ``state`` ``failed`` with the reason.

What a trial needs to decide whether its bag is complete is in :meth:`~RecorderSession.status`
(the ``recorder/status`` record): ``received`` (messages received for the open or last bag,
its latched replays included), ``messages`` (written into it), ``dropped`` (in total),
``state`` and ``failure``. The bag holds every message it received when ``state`` never was
``failed``, ``dropped`` did not grow and ``messages`` reached ``received`` by the stop.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
import json
from pathlib import Path
import queue
import socket
import threading
import time
from typing import Any, Protocol

from .bag_writer import LIBRARY, ROS_DISTRO, BagError, BagMetadataError, BagWriter
from .errors import SgiRecordingError
from .msg_definitions import MessageDefinitionError

LATCHED_CACHE_DEPTH = 10  # last messages kept per transient-local topic, replayed into each bag
COMMAND_TIMEOUT_S = 15.0
IDLE_POLL_S = 0.05        # how long the writer waits on an empty queue before a flush check
ERROR_LOG_PERIOD_S = 5.0  # repeated write errors are logged at most this often


class RecorderSessionError(SgiRecordingError):
    """Root of the errors a session command raises; the message is the full reason."""


class AlreadyRecordingError(RecorderSessionError):
    """A start while a bag is open (``bag`` is the open one)."""

    def __init__(self, bag: str | None) -> None:
        super().__init__(f'already recording to {bag}')
        self.bag = bag


class NotRecordingError(RecorderSessionError):
    """A stop without an open bag."""

    def __init__(self) -> None:
        super().__init__('not recording')


class BagOpenError(RecorderSessionError):
    """The bag could not be created (``reason`` says why: exists, no permission, ...)."""

    def __init__(self, bag: Path | str, reason: str) -> None:
        super().__init__(f'cannot open bag {bag}: {reason}')
        self.bag = str(bag)
        self.reason = reason


class MetadataRecordError(RecorderSessionError):
    """A ``trial/metadata`` message that is no record (not JSON, not an object, nested too
    deeply, an integer past Python's digit limit); the message says why, with an excerpt."""


class BagCloseError(RecorderSessionError):
    """The bag could not be closed (or had been abandoned after a write error)."""

    def __init__(self, bag: Path | str | None, reason: str) -> None:
        super().__init__(f'{bag}: close failed: {reason}')
        self.bag = None if bag is None else str(bag)
        self.reason = reason


class SessionLog(Protocol):
    """Where the session reports (an rclpy node's logger, or :mod:`logging`'s)."""

    def info(self, message: str) -> Any: ...

    def error(self, message: str) -> Any: ...


@dataclass(frozen=True)
class RecordedTopic:
    """A topic the session records: name, ``pkg/msg/Type``, the publishers' offered QoS
    (rosbag2 v9 dicts) and whether it is latched (its last messages go into every bag)."""

    name: str
    type: str
    offered_qos: Sequence[Mapping[str, Any]] = ()
    latched: bool = False


@dataclass(frozen=True)
class SessionCounts:
    """Counters of a session (messages unless named bytes)."""

    received: int         # offered while recording, whatever became of them
    written_in_bag: int   # in the open (or last) bag, latched replays included
    written_total: int    # since the session started
    bytes_total: int      # serialized payload written since the session started
    dropped: int          # refused: the queue was full
    write_errors: int     # failed bag operations
    discarded: int        # arrived for an abandoned bag, or for a topic the bag could not add
    queue_depth: int      # waiting for the writer thread now


@dataclass
class _Command:
    kind: str  # 'open', 'close', 'topic', 'metadata', 'stop-thread'
    args: tuple = ()
    done: threading.Event = field(default_factory=threading.Event)
    result: Any = None
    error: str | None = None


def metadata_record(obj: Mapping[str, Any]) -> tuple[str, dict[str, str]]:
    """A ``trial/metadata`` JSON object -> (record name, str->str map; nested values as JSON)."""
    name = str(obj.get('name') or 'trial_metadata')
    data = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            for k, v in obj.items()}
    return name, data


def parse_metadata(text: str) -> tuple[str, dict[str, str]]:
    """A ``trial/metadata`` message's text -> (record name, str->str map), or
    MetadataRecordError. Hostile input (deep nesting: RecursionError; a 5000-digit integer:
    ValueError) is refused like any other bad record, never raised out of a callback."""
    excerpt = ' '.join(str(text)[:120].split())
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError) as err:
        reason = 'nested too deeply' if isinstance(err, RecursionError) else f'not JSON ({err})'
        raise MetadataRecordError(f'trial/metadata is {reason}: {excerpt!r}') from None
    if not isinstance(obj, dict):
        raise MetadataRecordError(f'trial/metadata is not a JSON object: {excerpt!r}')
    try:
        return metadata_record(obj)
    except (ValueError, RecursionError) as err:
        raise MetadataRecordError(f'trial/metadata cannot be stored ({type(err).__name__}): '
                                  f'{excerpt!r}') from None


def next_bag_path(output_dir: Path | str, prefix: str, counter: int,
                  now: datetime | None = None) -> tuple[Path, int]:
    """The first free ``<output_dir>/<prefix>_<YYYYmmdd-HHMMSS>_<n>`` with ``n >= counter``.

    Returns the path and the counter to pass next time.
    """
    out = Path(output_dir).expanduser()
    stamp = (now or datetime.now()).strftime('%Y%m%d-%H%M%S')
    while True:
        candidate = out / f'{prefix}_{stamp}_{counter}'
        counter += 1
        if not candidate.exists():
            return candidate, counter


def recording_info(bag: Path | str, node: str, parameters: Mapping[str, Any],
                   subscribed_topics: Iterable[str]) -> tuple[str, dict[str, str]]:
    """The ``recording_info`` metadata record: who wrote the bag, how, from what."""
    return 'recording_info', {
        'name': 'recording_info',
        'writer': f'sgi_release recorder_node ({LIBRARY})',
        'host': socket.gethostname(),
        'ros_distro': ROS_DISTRO,
        'node': node,
        'bag': str(bag),
        'started_utc': datetime.now(UTC).isoformat(timespec='milliseconds'),
        'parameters': json.dumps(dict(parameters), sort_keys=True),
        'subscribed_topics': json.dumps(sorted(subscribed_topics)),
    }


class RecorderSession:
    """One recorder's queue and writer thread; at most one bag open at a time.

    ``queue_size``: messages buffered between :meth:`offer` and the writer (beyond: dropped).
    ``log``: receives the errors the writer thread cannot raise. ``bag_factory`` makes the
    bag (``BagWriter`` unless a test wraps it). The writer thread starts here; end it with
    :meth:`shutdown`.
    """

    def __init__(self, queue_size: int, log: SessionLog, *,
                 command_timeout_s: float = COMMAND_TIMEOUT_S,
                 idle_poll_s: float = IDLE_POLL_S,
                 latched_cache_depth: int = LATCHED_CACHE_DEPTH,
                 bag_factory: Callable[..., BagWriter] = BagWriter,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not isinstance(queue_size, int) or queue_size < 1:
            raise RecorderSessionError(f'queue_size={queue_size!r}: need an int >= 1')
        if not command_timeout_s > 0 or not idle_poll_s > 0:
            raise RecorderSessionError(
                f'command_timeout_s={command_timeout_s!r}, idle_poll_s={idle_poll_s!r}: '
                'need seconds > 0')
        self._log = log
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._command_timeout_s = float(command_timeout_s)
        self._idle_poll_s = float(idle_poll_s)
        self._cache_depth = int(latched_cache_depth)
        self._bag_factory = bag_factory
        self._clock = clock
        self._topic_names: set[str] = set()
        self._latched_topics: set[str] = set()
        self._latched_cache: dict[str, list[tuple[bytes, int, int]]] = {}
        self._pending_metadata: list[tuple[str, dict[str, str]]] = []
        self._recording = False
        self._bag_path: str | None = None
        # Counters: ints, each written by one thread only (the writer thread, or the
        # producer for received/dropped); reading them from another thread is safe under
        # the GIL.
        self._received = 0
        self._received_at_open = 0  # _received when the open (or last) bag was opened
        self._opened_with = 0       # latched messages written into it at the open
        self._dropped = 0
        self._written_in_bag = 0
        self._written_total = 0
        self._bytes_total = 0
        self._write_errors = 0
        self._discarded = 0
        self._metadata_rejected = 0
        self._bag_failed = False  # set by the writer thread when it abandons the open bag
        self._thread_failure = ''  # why the writer thread died ('' while it runs)
        self._metadata_in_bag: list[str] = []
        self._last_error = ''
        self._last_error_logged = -float('inf')
        self._first_drop_logged = False
        self._stopped = False
        self._thread = threading.Thread(target=self._writer_loop, name='bag-writer',
                                        daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ state
    @property
    def active(self) -> bool:
        """Between a successful :meth:`start` and the :meth:`stop` (even if the bag failed)."""
        return self._recording

    @property
    def bag_path(self) -> str | None:
        """The open bag's directory, or None."""
        return self._bag_path

    @property
    def last_error(self) -> str:
        """The last write error (``Type: message``), '' since the last successful open."""
        return self._last_error

    @property
    def topics(self) -> set[str]:
        """Names of the topics added so far."""
        return set(self._topic_names)

    def counts(self) -> SessionCounts:
        return SessionCounts(
            received=self._received, written_in_bag=self._written_in_bag,
            written_total=self._written_total, bytes_total=self._bytes_total,
            dropped=self._dropped, write_errors=self._write_errors,
            discarded=self._discarded, queue_depth=self._queue.qsize())

    @property
    def failure(self) -> str:
        """Why the session cannot record (the writer thread died, or the open bag was
        abandoned after a write error); '' when it can."""
        if self._thread_failure:
            return self._thread_failure
        if not self._thread.is_alive() and not self._stopped:
            return 'writer thread is not running'
        if self._recording and self._bag_failed:
            return f'bag abandoned after a write error: {self._last_error}'
        return ''

    @property
    def received_in_bag(self) -> int:
        """Messages received for the open (or last) bag: its latched replays plus every
        message offered while it was open, written or not."""
        return self._opened_with + self._received - self._received_at_open

    def status(self) -> dict[str, Any]:
        """The ``recorder/status`` JSON object (the fields of sgi_common.records'
        RecorderStatus)."""
        failure = self.failure
        # A bag abandoned after a write error, or a dead writer, is not recording, whatever
        # was requested.
        recording = self._recording and not failure
        state = 'failed' if failure else 'recording' if recording else 'idle'
        return {'recording': recording, 'bag': self._bag_path,
                'messages': self._written_in_bag, 'dropped': self._dropped,
                'metadata': list(self._metadata_in_bag), 'state': state,
                'received': self.received_in_bag, 'failure': failure or None}

    def health(self) -> tuple[str, str]:
        """(``'OK'``/``'WARN'``/``'ERROR'``, message) for a diagnostics status."""
        level = 'OK'
        message = 'recording' if self._recording else 'idle'
        if self._dropped:
            level, message = 'WARN', f'{message}; {self._dropped} dropped'
        if self._write_errors:
            level, message = 'ERROR', f'{message}; write error: {self._last_error}'
        if self._thread_failure:
            level, message = 'ERROR', f'{message}; {self._thread_failure}'
        return level, message

    def diagnostic_values(self) -> dict[str, str]:
        """The diagnostics key/values (all strings)."""
        c = self.counts()
        return {
            'recording': str(self._recording).lower(), 'bag': self._bag_path or '',
            'messages_in_bag': str(c.written_in_bag),
            'messages_written_total': str(c.written_total),
            'messages_dropped': str(c.dropped), 'bytes_written': str(c.bytes_total),
            'queue_depth': str(c.queue_depth), 'topics': str(len(self._topic_names)),
            'write_errors': str(c.write_errors),
            'messages_discarded_after_error': str(c.discarded),
            'messages_received_in_bag': str(self.received_in_bag),
            'metadata_rejected': str(self._metadata_rejected),
            'failure': self.failure}

    # ------------------------------------------------------------------ producer side
    def add_topic(self, topic: RecordedTopic) -> None:
        """Record ``topic`` from now on (in the open bag, if any, and in every later one)."""
        self._topic_names.add(topic.name)
        if topic.latched:
            self._latched_topics.add(topic.name)
        self._enqueue(_Command('topic', (topic,)), wait=False)

    def offer(self, topic: str, data: bytes, log_ns: int, publish_ns: int) -> bool:
        """Hand over one serialized message (times in ns); False if it was not queued.

        Hot path: no logging after the first drop, one queue put. A latched topic's last
        messages are kept even between bags, to open the next bag with them.
        """
        if topic in self._latched_topics:
            cache = self._latched_cache.setdefault(topic, [])
            cache.append((data, log_ns, publish_ns))
            del cache[:-self._cache_depth]
        if not self._recording:
            return False
        self._received += 1
        try:
            self._queue.put_nowait(('msg', topic, data, log_ns, publish_ns))
        except queue.Full:
            self._dropped += 1
            if not self._first_drop_logged:
                self._first_drop_logged = True
                self._log.error(
                    f'writer queue full ({self._queue.maxsize}): dropping messages '
                    f'(first on {topic}); see /diagnostics for the count')
            return False
        return True

    def add_metadata_text(self, text: str) -> str:
        """Parse a ``trial/metadata`` message (:func:`parse_metadata`) and add it; returns the
        record name. A bad one is counted (``metadata_rejected`` on the diagnostics) and
        raised as MetadataRecordError for the caller to log."""
        try:
            name, data = parse_metadata(text)
        except MetadataRecordError:
            self._metadata_rejected += 1
            raise
        self.add_metadata(name, data)
        return name

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record for the open bag, or for the next one when none is open."""
        if self._recording:
            self._enqueue(_Command('metadata', (name, dict(data))), wait=False)
        else:
            # Arrived between bags (e.g. the trial condition sent before start): goes into
            # the next bag.
            self._pending_metadata.append((name, dict(data)))

    # ------------------------------------------------------------------ commands
    def start(self, path: Path | str, flush_period_s: float, chunk_size: int,
              metadata: Sequence[tuple[str, Mapping[str, str]]] = ()) -> Path:
        """Open the bag ``path`` (a new directory) and record into it; returns ``path``.

        The bag gets ``metadata``, then the records that arrived since the last bag, then
        the cached latched messages (in publish-time order). Raises
        :class:`AlreadyRecordingError` or :class:`BagOpenError`.
        """
        if self._recording:
            raise AlreadyRecordingError(self._bag_path)
        path = Path(path)
        if self.failure:
            raise BagOpenError(path, self.failure)
        records = [(name, dict(data)) for name, data in metadata] + self._pending_metadata
        cmd = _Command('open', (path, float(flush_period_s), int(chunk_size),
                                self._latched_snapshot(), records))
        # offer() counts nothing while not recording: this snapshot is exact.
        received_at_open = self._received
        self._enqueue(cmd, wait=True)
        if cmd.error is not None:
            raise BagOpenError(path, cmd.error)
        self._pending_metadata.clear()
        self._received_at_open = received_at_open
        self._recording = True
        self._bag_path = str(path)
        return path

    def stop(self) -> int:
        """Close the open bag after every message offered before; returns its message count.

        Raises :class:`NotRecordingError`, or :class:`BagCloseError` (the session is idle
        afterwards either way).
        """
        if not self._recording:
            raise NotRecordingError()
        self._recording = False
        path = self._bag_path
        if self._thread_failure:
            self._bag_path = None
            raise BagCloseError(path, self._thread_failure)
        cmd = _Command('close')
        self._enqueue(cmd, wait=True)
        self._bag_path = None
        if cmd.error is not None:
            raise BagCloseError(path, cmd.error)
        return int(cmd.result)

    def shutdown(self) -> str | None:
        """Close an open bag so it is readable, and end the writer thread.

        Returns the closed bag's path (None if none was open); raises
        :class:`BagCloseError` if closing it failed. A second call does nothing.
        """
        if self._stopped:
            return None
        self._stopped = True
        self._recording = False
        if self._thread_failure:
            path, self._bag_path = self._bag_path, None
            if path is not None:
                raise BagCloseError(path, self._thread_failure)
            return None
        cmd = _Command('stop-thread')
        self._enqueue(cmd, wait=True)
        self._thread.join(timeout=self._command_timeout_s)
        path, self._bag_path = self._bag_path, None
        if path is not None and cmd.error is not None:
            raise BagCloseError(path, cmd.error)
        return path

    # ------------------------------------------------------------------ helpers
    def _latched_snapshot(self) -> list[tuple[str, bytes, int, int]]:
        return [(topic, data, log_ns, pub_ns)
                for topic, cache in self._latched_cache.items()
                for data, log_ns, pub_ns in cache]

    def _enqueue(self, cmd: _Command, wait: bool) -> None:
        if self._thread_failure:
            cmd.error = self._thread_failure
            return
        try:
            self._queue.put(('cmd', cmd), timeout=self._command_timeout_s)
        except queue.Full:
            cmd.error = 'writer queue full'
            self._log.error(f'writer queue full: {cmd.kind} command lost')
            return
        if wait and not cmd.done.wait(self._command_timeout_s):
            cmd.error = f'writer thread did not answer within {self._command_timeout_s} s'

    # ------------------------------------------------------------------ writer thread
    def _writer_loop(self) -> None:
        bag: BagWriter | None = None
        topics: dict[str, RecordedTopic] = {}
        in_bag: set[str] = set()  # topics the open bag has a channel for
        cmd: _Command | None = None
        try:
            while True:
                cmd = None
                try:
                    item = self._queue.get(timeout=self._idle_poll_s)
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
                cmd = item[1]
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
        except Exception as err:  # noqa: BLE001 - reported: the thread must not die silently
            self._writer_died(err, bag, cmd)

    def _writer_died(self, err: Exception, bag: BagWriter | None,
                     cmd: _Command | None) -> None:
        """The writer thread met an error no bag operation should raise: make the open bag
        readable if possible, record why (status: failed), and answer every command still
        waiting."""
        failure = f'writer thread died: {type(err).__name__}: {err}'
        self._log.error(f'{failure}; nothing more is written (the recorder must be restarted)')
        if bag is not None:
            try:
                bag.close()
            except Exception as close_err:  # noqa: BLE001 - reported; the bag stays recoverable
                self._log.error(f'closing the bag after the writer died failed '
                                f'({type(close_err).__name__}: {close_err}): run bag_recover')
                bag.abort()
        # Set only now: whoever sees the failure finds the bag closed already.
        self._thread_failure = failure
        if cmd is not None:  # the command being carried out when it died
            cmd.error = failure
            cmd.done.set()
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item[0] == 'msg':
                self._discarded += 1
            else:
                item[1].error = failure
                item[1].done.set()

    def _add_topic(self, bag: BagWriter, entry: RecordedTopic) -> bool:
        """Give the bag a channel for ``entry``; a topic whose schema fails is left out."""
        try:
            bag.add_topic(entry.name, entry.type, list(entry.offered_qos))
            return True
        except (MessageDefinitionError, BagMetadataError) as err:
            self._log.error(f'not recording {entry.name} [{entry.type}]: {err}')
            return False

    def _open_bag(self, cmd: _Command, topics: dict[str, RecordedTopic]
                  ) -> tuple[BagWriter | None, set[str]]:
        path, flush_period_s, chunk_size, latched, metadata = cmd.args
        try:
            bag = self._bag_factory(path, flush_period_s=flush_period_s, chunk_size=chunk_size)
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
        self._opened_with = bag.message_count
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

    def _guarded(self, bag: BagWriter, fn: Callable[..., Any], *args: Any) -> BagWriter | None:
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
        now = self._clock()
        if self._write_errors == 1:
            self._last_error_logged = now
            self._log.error(f'bag write failed, bag abandoned: {self._last_error}')
        elif now - self._last_error_logged >= ERROR_LOG_PERIOD_S:
            self._last_error_logged = now
            self._log.error(f'bag write failed: {self._last_error}')
