"""Read a bag back with the two independent readers (for tests and analysis; no rclpy).

* :func:`read_mcap_ros2`: the ``mcap`` reader with ``mcap_ros2``'s decoder, which builds its
  deserializer from the schema text stored in the file.
* :func:`read_rosbags`: ``rosbags.rosbag2.Reader`` (reads ``metadata.yaml`` and the MCAP
  itself) with a ``rosbags`` typestore, by default its built-in Jazzy types, so decoding
  does not depend on the schema text this package wrote.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from .bag_writer import BagError


@dataclass
class ReadMessage:
    """One message as a reader returns it; ``publish_time_ns`` is None where not exposed."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int | None
    msg: Any


def mcap_path(bag: Path | str) -> Path:
    """The single ``.mcap`` file of a bag directory (or the path itself if it is a file)."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{bag} holds {len(files)} .mcap files, expected one')
    return files[0]


def read_mcap_ros2(bag: Path | str) -> list[ReadMessage]:
    """Every message, in file order, decoded by ``mcap_ros2`` from the stored schemas."""
    out = []
    with open(mcap_path(bag), 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False):
            out.append(ReadMessage(channel.topic, schema.name, message.log_time,
                                   message.publish_time, decoded))
    return out


def mcap_metadata(bag: Path | str) -> dict[str, dict[str, str]]:
    """MCAP Metadata records by name (the last one wins if a name repeats)."""
    with open(mcap_path(bag), 'rb') as stream:
        reader = make_reader(stream)
        return {record.name: dict(record.metadata) for record in reader.iter_metadata()}


def mcap_channels(bag: Path | str) -> dict[str, tuple[str, dict[str, str]]]:
    """topic -> (schema name, channel metadata) from the summary."""
    with open(mcap_path(bag), 'rb') as stream:
        summary = make_reader(stream).get_summary()
        if summary is None:
            raise BagError(f'{bag} has no summary section')
        return {c.topic: (summary.schemas[c.schema_id].name, dict(c.metadata))
                for c in summary.channels.values()}


def jazzy_typestore() -> Any:
    """rosbags' built-in ROS 2 Jazzy type store."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def iter_rosbags(bag_dir: Path | str, typestore: Any = None) -> Iterator[ReadMessage]:
    """Messages through ``rosbags`` (log time order), deserialized with ``typestore``."""
    from rosbags.rosbag2 import Reader

    store = typestore if typestore is not None else jazzy_typestore()
    with Reader(Path(bag_dir)) as reader:
        for connection, timestamp, raw in reader.messages():
            yield ReadMessage(connection.topic, connection.msgtype, timestamp, None,
                              store.deserialize_cdr(raw, connection.msgtype))


def read_rosbags(bag_dir: Path | str, typestore: Any = None) -> list[ReadMessage]:
    """All of :func:`iter_rosbags` as a list."""
    return list(iter_rosbags(bag_dir, typestore))
