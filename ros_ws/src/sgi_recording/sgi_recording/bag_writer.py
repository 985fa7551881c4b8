"""A rosbag2-compatible (Jazzy, metadata version 9) MCAP bag writer for serialized CDR messages.

No rclpy here: the recorder node hands over the CDR bytes it received (``raw=True``) with the
receive and publish times, and this module writes them unchanged. Layout as rosbag2 Jazzy
writes it: a NEW directory ``<name>/`` holding ``<name>_0.mcap`` (profile ``ros2``, schema
encoding ``ros2msg``, message encoding ``cdr``, zstd-compressed chunks) and ``metadata.yaml``.

Crash safety: a chunk is only readable once it is complete, so besides the size limit the
current chunk is closed and the file flushed at least every ``flush_period_s`` (by
:meth:`BagWriter.write` or by the owner calling :meth:`BagWriter.maybe_flush` when idle).
Each flush (and the close, and each metadata record) ends with an ``fsync`` of the file
(:func:`sgi_common.durable.fsync`): what a flush wrote is on the disk, so a SIGKILL or a power
cut loses at most about one flush period; ``bag_recover`` salvages the rest. The new bag
directory and its MCAP file are made durable at once (fsync of the file and both
directories), and ``metadata.yaml`` is replaced atomically
(:func:`sgi_common.durable.write_atomic`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
import io
from pathlib import Path
import time
from typing import Any

from mcap.writer import CompressionType, Writer
from sgi_common.durable import fsync, fsync_directory, write_atomic
import yaml

from .errors import SgiRecordingError
from .msg_definitions import full_definition, normalize_type_name, type_description_hash

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
DEFAULT_CHUNK_SIZE = 768 * 1024  # bytes, rosbag2's MCAP default
DEFAULT_FLUSH_PERIOD_S = 0.5
# rmw's RMW_DURATION_INFINITE (INT64_MAX ns) as rosbag2 Jazzy writes it: {sec, nsec}.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}


def _package_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return 'unknown'


LIBRARY = f'sgi_release-bag_writer/{_package_version("sgi_release")}; ' \
    f'mcap-python/{_package_version("mcap")}'


class BagError(SgiRecordingError):
    """Root of the bag writing/reading errors."""


class BagExistsError(BagError, FileExistsError):
    """The bag directory exists already; bags are never overwritten."""


class BagClosedError(BagError):
    """A write to a bag that was closed (or failed) already."""


class UnknownTopicError(BagError, KeyError):
    """A message for a topic that was never added with :meth:`BagWriter.add_topic`."""


class BagMetadataError(BagError, ValueError):
    """A metadata record or QoS description that cannot be stored as given."""


def qos_profile(reliability: str = 'reliable', durability: str = 'volatile',
                history: str = 'keep_last', depth: int = 10,
                liveliness: str = 'automatic') -> dict[str, Any]:
    """One offered QoS profile in the rosbag2 v9 layout (durations unset = infinite)."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(INFINITE_DURATION),
        'lifespan': dict(INFINITE_DURATION),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(INFINITE_DURATION),
        'avoid_ros_namespace_conventions': False,
    }


def qos_profiles_to_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel (a YAML sequence, as rosbag2)."""
    if not profiles:
        return ''
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False)


def _qos_profiles(value: str | Sequence[Mapping[str, Any]] | None) -> list[dict[str, Any]]:
    if value is None:
        return []
    if isinstance(value, str):
        if not value.strip():
            return []
        try:
            loaded = yaml.safe_load(value)
        except yaml.YAMLError as err:
            raise BagMetadataError(f'offered QoS is not YAML: {value!r} ({err})') from err
        value = loaded if isinstance(loaded, list) else [loaded]
    profiles = []
    for entry in value:
        if not isinstance(entry, Mapping):
            raise BagMetadataError(f'offered QoS entry {entry!r} is not a mapping')
        profiles.append(dict(entry))
    return profiles


@dataclass
class TopicInfo:
    """What the bag knows of one topic (an MCAP channel)."""

    name: str
    type: str
    channel_id: int
    offered_qos_profiles: list[dict[str, Any]]
    type_hash: str
    message_count: int = 0


@dataclass
class BagSummary:
    """Result of :meth:`BagWriter.close`: where the bag is and what went in."""

    path: Path
    mcap_path: Path
    message_count: int
    bytes_written: int
    start_ns: int
    end_ns: int
    topics: dict[str, int] = field(default_factory=dict)


class BagWriter:
    """Writes one rosbag2 MCAP bag; not thread-safe (the recorder uses one writer thread).

    ``bag_dir`` must not exist; its parent is created if needed. ``flush_period_s`` bounds
    what an abrupt kill can lose (seconds); ``chunk_size`` is in bytes (uncompressed).
    ``clock`` (seconds, monotonic) is injectable for tests.
    """

    def __init__(self, bag_dir: Path | str, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = DEFAULT_FLUSH_PERIOD_S, compression: str = 'zstd',
                 custom_data: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if chunk_size <= 0:
            raise BagMetadataError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        if not flush_period_s > 0:
            raise BagMetadataError(f'flush_period_s must be > 0 s, got {flush_period_s}')
        kinds = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                 'none': CompressionType.NONE}
        if compression not in kinds:
            raise BagMetadataError(f'compression {compression!r} is not one of {sorted(kinds)}')
        self.path = Path(bag_dir)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.path.mkdir()
        except FileExistsError as err:
            raise BagExistsError(f'bag directory {self.path} exists; refusing to overwrite') \
                from err
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._clock = clock
        self._flush_period_s = float(flush_period_s)
        self._file: io.BufferedWriter | None = open(self.mcap_path, 'xb')  # noqa: SIM115
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=kinds[compression])
        # The python mcap Writer closes a chunk only when it is full; closing it on time is
        # what bounds a crash's loss. Fail loudly here if a new mcap version renamed it.
        self._finalize_chunk = getattr(self._writer, '_Writer__finalize_chunk', None)
        if self._finalize_chunk is None:
            raise BagError(f'mcap {_package_version("mcap")} Writer has no chunk finalizer')
        self._writer.start(profile='ros2', library=LIBRARY)
        self._file.flush()
        # The bag's directory entries must survive a power cut too, or the fsync'd data of
        # every later flush sits in a file that no directory names.
        fsync(self._file.fileno())
        fsync_directory(self.path)
        fsync_directory(self.path.parent)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, TopicInfo] = {}
        self._message_count = 0
        self._bytes = 0
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._last_flush = clock()
        self._unflushed = 0
        self._closed = False

    # ----------------------------------------------------------------- properties
    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def bytes_written(self) -> int:
        """Serialized message bytes written so far (payload, not file size)."""
        return self._bytes

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return dict(self._topics)

    # ----------------------------------------------------------------- writing
    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: str | Sequence[Mapping[str, Any]] | None = None, *,
                  definition: str | None = None, schema_encoding: str = 'ros2msg',
                  type_hash: str | None = None) -> int:
        """Register a topic (MCAP channel) of ``type_name``; return its channel id.

        ``offered_qos_profiles`` is the publishers' QoS, as the YAML string rosbag2 stores in
        the channel or as a list of :func:`qos_profile` dicts. The schema is built from the
        installed ``.msg`` files unless ``definition`` (with ``schema_encoding``) is given, as
        when recovery copies a bag; likewise ``type_hash``. Adding a topic twice with the
        same type returns the existing channel.
        """
        self._check_open()
        full_type = normalize_type_name(type_name)
        existing = self._topics.get(name)
        if existing is not None:
            if existing.type != full_type:
                raise BagMetadataError(
                    f'topic {name!r} is {existing.type} in this bag, not {full_type}')
            return existing.channel_id
        profiles = _qos_profiles(offered_qos_profiles)
        schema_id = self._schemas.get(full_type)
        if schema_id is None:
            text = full_definition(full_type) if definition is None else definition
            schema_id = self._writer.register_schema(
                name=full_type, encoding=schema_encoding, data=text.encode('utf-8'))
            self._schemas[full_type] = schema_id
        if type_hash is None:
            type_hash = type_description_hash(full_type)
        channel_id = self._writer.register_channel(
            topic=name, message_encoding='cdr', schema_id=schema_id,
            metadata={'offered_qos_profiles': qos_profiles_to_yaml(profiles),
                      'topic_type_hash': type_hash})
        self._topics[name] = TopicInfo(name, full_type, channel_id, profiles, type_hash)
        return channel_id

    def write(self, topic: str, serialized_cdr: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized message; times in ns since the epoch (receive, publish)."""
        self._check_open()
        info = self._topics.get(topic)
        if info is None:
            raise UnknownTopicError(f'topic {topic!r} was not added to bag {self.path}')
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        self._writer.add_message(
            channel_id=info.channel_id, log_time=log_time_ns, data=bytes(serialized_cdr),
            publish_time=publish_time_ns, sequence=info.message_count & 0xFFFFFFFF)
        info.message_count += 1
        self._message_count += 1
        self._bytes += len(serialized_cdr)
        self._unflushed += 1
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if self._end_ns is None or log_time_ns > self._end_ns:
            self._end_ns = log_time_ns
        self.maybe_flush()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP Metadata record ``name`` (string keys and values only)."""
        self._check_open()
        if not isinstance(name, str) or not name:
            raise BagMetadataError(f'metadata record name must be a non-empty string: {name!r}')
        bad = {k: v for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)}
        if bad:
            raise BagMetadataError(f'metadata {name!r} has non-string entries: {bad!r}')
        self._writer.add_metadata(name, dict(data))
        self._file.flush()
        fsync(self._file.fileno())

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (written on close)."""
        self._custom_data[str(key)] = str(value)

    def maybe_flush(self) -> bool:
        """Close the open chunk and flush the file if the flush period has passed."""
        if self._closed or self._unflushed == 0:
            return False
        if self._clock() - self._last_flush < self._flush_period_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and put the file on the disk (fsync):
        what this wrote survives a power cut."""
        self._check_open()
        self._finalize_chunk()
        self._file.flush()
        fsync(self._file.fileno())
        self._last_flush = self._clock()
        self._unflushed = 0

    def close(self) -> BagSummary:
        """Write the summary, index and ``metadata.yaml``; the bag is complete afterwards."""
        self._check_open()
        self._closed = True
        try:
            metadata = self.bag_metadata()
            self._writer.add_metadata('rosbag2', {
                'serialized_metadata': yaml.safe_dump(
                    metadata['rosbag2_bagfile_information'], sort_keys=False)})
            self._writer.finish()
            self._file.flush()
            fsync(self._file.fileno())
        finally:
            self._file.close()
            self._file = None
        write_metadata_yaml(self.path, metadata)
        return BagSummary(
            path=self.path, mcap_path=self.mcap_path, message_count=self._message_count,
            bytes_written=self._bytes, start_ns=self._start_ns or 0, end_ns=self._end_ns or 0,
            topics={t.name: t.message_count for t in self._topics.values()})

    def abort(self) -> None:
        """Close the file without a summary (what a crash leaves; for tests and errors)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self._closed = True

    def bag_metadata(self) -> dict[str, Any]:
        """``metadata.yaml`` content (rosbag2 v9) for what has been written so far."""
        return bag_metadata_dict(
            relative_file=self.mcap_path.name, topics=list(self._topics.values()),
            start_ns=self._start_ns, end_ns=self._end_ns, custom_data=self._custom_data)

    def _check_open(self) -> None:
        if self._closed:
            raise BagClosedError(f'bag {self.path} is closed')

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._closed:
            self.close()


def bag_metadata_dict(relative_file: str, topics: Sequence[TopicInfo], start_ns: int | None,
                      end_ns: int | None, custom_data: Mapping[str, str] | None = None
                      ) -> dict[str, Any]:
    """rosbag2 v9 ``metadata.yaml`` content, keys in the order rosbag2's yaml.hpp emits them.

    Chunk compression inside MCAP is storage-level, which rosbag2 records as empty
    ``compression_format``/``compression_mode`` (those name file/message compression).
    """
    start = int(start_ns or 0)
    duration = max(0, int(end_ns or 0) - start) if start_ns is not None else 0
    count = sum(t.message_count for t in topics)
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': 'cdr',
                'offered_qos_profiles': [dict(p) for p in t.offered_qos_profiles],
                'type_description_hash': t.type_hash,
            }, 'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [relative_file],
        'files': [{
            'path': relative_file,
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration},
            'message_count': count,
        }],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }}


def write_metadata_yaml(bag_dir: Path, metadata: Mapping[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically and durably (sgi_common.durable.write_atomic: temp
    file, fsync, rename, fsync of the directory), so neither a crash nor a power cut leaves
    half a file."""
    return write_atomic(Path(bag_dir) / 'metadata.yaml',
                        yaml.safe_dump(dict(metadata), sort_keys=False,
                                       default_flow_style=False))
