"""Salvage a bag whose recorder died (SIGKILL, power): no summary, the last chunk cut short.

Neither ``mcap_ros2`` nor ``rosbags`` opens such a file (they need the summary section), and
the python ``mcap`` package has no recover command. :func:`recover` reads the file record by
record with mcap's stream reader, keeps every complete chunk (its CRC checked) and every
complete metadata record, and writes them to a NEW bag directory next to the source
(``<bag>_recovered/``, never overwriting), with ``metadata.yaml``; the source is not touched.

CLI (console script ``bag_recover``)::

    bag_recover PATH [--output DIR]

PATH is a bag directory or one ``.mcap`` file. Exit status 0 when something was recovered,
2 on a foreign or unreadable file: not MCAP, another profile, or a ros2-profile file whose
channels are not cdr messages with a ros2 schema (nothing is written then).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
import shutil
import struct
import sys
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
import zstandard

from .bag_writer import BagError, BagMetadataError, BagWriter
from .msg_definitions import MessageDefinitionError

# Metadata records the writer regenerates itself rather than copying stale ones.
_REGENERATED_METADATA = {'rosbag2'}
# Schema encodings rosbag2's MCAP storage writes (.msg text, or IDL for IDL-only types).
ROS2_SCHEMA_ENCODINGS = frozenset({'ros2msg', 'ros2idl'})


class BagRecoveryError(BagError):
    """The input is not an MCAP bag this tool can read (the path and the reason are given)."""


class _Truncated(Exception):  # noqa: N818 - internal control flow, never escapes this module
    """A read ran past the end of the file: the record being read is incomplete."""


class _StrictStream:
    """A file wrapper whose ``read`` raises on a short read (mcap's reader returns short)."""

    def __init__(self, raw: BinaryIO) -> None:
        self._raw = raw

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        if size is not None and size >= 0 and len(data) < size:
            raise _Truncated(f'wanted {size} bytes at offset {self._raw.tell() - len(data)}, '
                             f'file has {len(data)}')
        return data

    def tell(self) -> int:
        return self._raw.tell()


@dataclass
class RecoveryReport:
    """What :func:`recover` kept and lost."""

    source: Path
    output: Path | None
    was_complete: bool = False
    messages_kept: int = 0
    chunks_kept: int = 0
    chunks_lost: int = 0
    metadata_kept: list[str] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    bytes_total: int = 0
    bytes_unreadable: int = 0
    stop_reason: str = ''

    def text(self) -> str:
        """A human summary, one fact per line."""
        lines = [f'source: {self.source}',
                 f'recovered bag: {self.output}',
                 f'source was complete: {self.was_complete}',
                 f'messages kept: {self.messages_kept} in {self.chunks_kept} chunks',
                 f'corrupt chunks dropped: {self.chunks_lost}',
                 f'unreadable tail: {self.bytes_unreadable} of {self.bytes_total} bytes',
                 f'metadata records kept: {", ".join(self.metadata_kept) or "none"}']
        if self.last_log_time_ns is not None and self.first_log_time_ns is not None:
            span = (self.last_log_time_ns - self.first_log_time_ns) / 1e9
            lines.append(f'kept time span: {span:.3f} s, last message at '
                         f'{self.last_log_time_ns} ns')
        for topic, count in sorted(self.topics.items()):
            lines.append(f'  {topic}: {count}')
        if self.stop_reason:
            lines.append(f'stopped at: {self.stop_reason}')
        return '\n'.join(lines)


def _mcap_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(path.glob('*.mcap'))
        if files:
            return files
        raise BagRecoveryError(f'{path} holds no .mcap file')
    raise BagRecoveryError(f'{path} does not exist')


def _free_output(source_bag: Path) -> Path:
    candidate = source_bag.with_name(source_bag.name + '_recovered')
    n = 2
    while candidate.exists():
        candidate = source_bag.with_name(f'{source_bag.name}_recovered_{n}')
        n += 1
    return candidate


def recover(path: Path | str, output: Path | str | None = None) -> RecoveryReport:
    """Copy every complete chunk/message/metadata record of ``path`` into a new bag.

    ``path``: bag directory or ``.mcap`` file. ``output``: the new bag directory (must not
    exist); default ``<bag>_recovered`` next to the source (``_recovered_2``... if taken).
    """
    path = Path(path)
    files = _mcap_files(path)
    if output is None:
        if path.is_dir() or path.stem.startswith(path.parent.name + '_'):
            # A bag directory, or a file in rosbag2's <bag>/<bag>_0.mcap layout: next to
            # the bag directory.
            output = _free_output(path if path.is_dir() else path.parent)
        else:
            output = _free_output(path.with_suffix(''))
    output = Path(output)
    report = RecoveryReport(source=path, output=output)
    writer: BagWriter | None = None
    holder: list[BagWriter] = []  # the writer as soon as one is made, even if a file fails
    try:
        for mcap_file in files:
            writer = _recover_file(mcap_file, output, writer, report, holder)
    except BagRecoveryError:
        # Not a bag this tool can copy: leave nothing behind but the source.
        if holder:
            holder[0].abort()
            shutil.rmtree(holder[0].path)
        raise
    finally:
        if writer is not None and not writer.closed:
            writer.close()
    if writer is None:
        report.output = None
    return report


def _recover_file(mcap_file: Path, output: Path, writer: BagWriter | None,
                  report: RecoveryReport, holder: list[BagWriter]) -> BagWriter | None:
    report.bytes_total += mcap_file.stat().st_size
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    topic_of_channel: dict[int, str] = {}
    consumed = 0

    def ensure_writer() -> BagWriter:
        nonlocal writer
        if writer is None:
            writer = BagWriter(output)
            holder.append(writer)
        return writer

    def add_channel(channel: Channel) -> None:
        channels[channel.id] = channel

    def topic_for(channel_id: int) -> str:
        if channel_id in topic_of_channel:
            return topic_of_channel[channel_id]
        channel = channels.get(channel_id)
        if channel is None:
            raise BagRecoveryError(
                f'{mcap_file} has a message on channel {channel_id}, which it never defines')
        schema = _ros2_schema(mcap_file, channel, schemas)
        try:
            ensure_writer().add_topic(
                channel.topic, schema.name, channel.metadata.get('offered_qos_profiles', ''),
                definition=schema.data.decode('utf-8'), schema_encoding=schema.encoding,
                type_hash=channel.metadata.get('topic_type_hash', ''))
        except (MessageDefinitionError, BagMetadataError, UnicodeDecodeError) as err:
            raise BagRecoveryError(
                f'{mcap_file} is not a ros2 bag: topic {channel.topic!r} has schema '
                f'{schema.name!r} ({err})') from err
        topic_of_channel[channel_id] = channel.topic
        return channel.topic

    with open(mcap_file, 'rb') as raw:
        stream = _StrictStream(raw)
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=False)
        records = reader.records
        header_seen = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except _Truncated as err:
                if consumed == mcap_file.stat().st_size:
                    report.stop_reason = f'{mcap_file.name}: end of file, no summary written'
                else:
                    report.stop_reason = f'{mcap_file.name}: record cut short ({err})'
                break
            except (McapError, struct.error, UnicodeDecodeError, ValueError) as err:
                if not header_seen:
                    raise BagRecoveryError(
                        f'{mcap_file} is not an MCAP file ({type(err).__name__}: {err})') from err
                report.stop_reason = f'{mcap_file.name}: unreadable record ({err})'
                break
            if not header_seen:
                if not isinstance(record, Header):
                    raise BagRecoveryError(f'{mcap_file} does not start with an MCAP header')
                if record.profile != 'ros2':
                    raise BagRecoveryError(
                        f'{mcap_file} has MCAP profile {record.profile!r}, not ros2')
                header_seen = True
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except (CRCValidationError, McapError, zstandard.ZstdError, struct.error,
                        ValueError, RuntimeError) as err:
                    report.chunks_lost += 1
                    report.stop_reason = f'{mcap_file.name}: corrupt chunk ({err})'
                    break
                report.chunks_kept += 1
                for item in inner:
                    _take(item, schemas, add_channel, topic_for, ensure_writer, report)
            elif isinstance(record, (Schema, Channel, Message)):
                _take(record, schemas, add_channel, topic_for, ensure_writer, report)
            elif isinstance(record, Metadata):
                if record.name not in _REGENERATED_METADATA:
                    ensure_writer().add_metadata(record.name, record.metadata)
                    report.metadata_kept.append(record.name)
            elif isinstance(record, Footer):
                report.was_complete = True
            elif isinstance(record, DataEnd):
                pass
            consumed = stream.tell()
        if not header_seen:
            raise BagRecoveryError(f'{mcap_file} is empty or not an MCAP file')
    if not report.was_complete:
        report.bytes_unreadable += mcap_file.stat().st_size - consumed
    return writer


def _ros2_schema(mcap_file: Path, channel: Channel, schemas: dict[int, Schema]) -> Schema:
    """The channel's schema, if the channel is a ros2 one (cdr messages, a .msg schema)."""
    if channel.message_encoding != 'cdr':
        raise BagRecoveryError(
            f'{mcap_file} is not a ros2 bag: topic {channel.topic!r} has message encoding '
            f'{channel.message_encoding!r}, not cdr')
    schema = schemas.get(channel.schema_id)
    if schema is None:
        raise BagRecoveryError(
            f'{mcap_file} is not a ros2 bag: topic {channel.topic!r} has no schema '
            f'(schema id {channel.schema_id})')
    if schema.encoding not in ROS2_SCHEMA_ENCODINGS:
        raise BagRecoveryError(
            f'{mcap_file} is not a ros2 bag: topic {channel.topic!r} has schema encoding '
            f'{schema.encoding!r}, not one of {sorted(ROS2_SCHEMA_ENCODINGS)}')
    return schema


def _take(record: Schema | Channel | Message, schemas: dict[int, Schema], add_channel,
          topic_for, ensure_writer, report: RecoveryReport) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, Channel):
        add_channel(record)
    else:
        topic = topic_for(record.channel_id)
        ensure_writer().write(topic, record.data, record.log_time, record.publish_time)
        report.messages_kept += 1
        report.topics[topic] = report.topics.get(topic, 0) + 1
        if report.first_log_time_ns is None or record.log_time < report.first_log_time_ns:
            report.first_log_time_ns = record.log_time
        if report.last_log_time_ns is None or record.log_time > report.last_log_time_ns:
            report.last_log_time_ns = record.log_time


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='bag_recover',
        description='Recover the complete chunks of a truncated rosbag2 MCAP bag into a new bag.')
    parser.add_argument('path', type=Path, help='bag directory or .mcap file')
    parser.add_argument('--output', type=Path, default=None,
                        help='new bag directory (default: <bag>_recovered next to it)')
    args = parser.parse_args(argv)
    try:
        report = recover(args.path, args.output)
    except BagError as err:
        print(f'bag_recover: {err}', file=sys.stderr)
        return 2
    print(report.text())
    if report.output is None:
        print('bag_recover: nothing to recover (no complete message or metadata)',
              file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
