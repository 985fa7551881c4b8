"""Full ``ros2msg`` message definitions, built exactly as rosbag2 Jazzy writes them into MCAP.

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) does not parse the ``.msg`` grammar: it
keeps each ``.msg`` file's text verbatim (comments, constants, default values and all) and
finds the dependencies with one regular expression over the text. The full definition is the
root type's text, then every dependency not written yet, depth-first, each package's
dependencies in sorted order, each preceded by ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"``.
This module reproduces that rule from the ``.msg`` files the ROS wheels ship under
``<prefix>/share/<pkg>/msg/`` (no rclpy import, files only).
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import json
import os
from pathlib import Path
import re
import sys

from .errors import SgiRecordingError

DELIMITER = '=' * 80 + '\n'

# The field-type pattern of rosbag2 Jazzy (MSG_FIELD_TYPE_REGEX): a word at the start of a line,
# optionally followed by an array suffix, then whitespace. Comment lines start with '#' and
# bounded strings ('string<=5') never match, which is what rosbag2 relies on.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')

# rosbag2's PRIMITIVE_TYPES, plus 'wstring': rosbag2 Jazzy would look for a 'pkg/wstring'
# definition, fail and fall back to ros2idl for the whole type; no type this lab records has one.
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'})

_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')


class MessageDefinitionError(SgiRecordingError):
    """A message type name is malformed or its ``.msg`` file cannot be found."""


@dataclass(frozen=True)
class TypeName:
    """``package/namespace/Type`` split in parts (namespace ``msg`` when omitted)."""

    package: str
    namespace: str
    name: str

    @classmethod
    def parse(cls, type_name: str) -> TypeName:
        match = _TYPE_NAME.match(type_name)
        if match is None:
            raise MessageDefinitionError(
                f'message type name {type_name!r} is not pkg/Type or pkg/msg/Type')
        return cls(match.group(1), match.group(2) or 'msg', match.group(3))

    @property
    def full(self) -> str:
        """``pkg/msg/Type``, the name rosbag2 stores as the MCAP schema name."""
        return f'{self.package}/{self.namespace}/{self.name}'


def share_prefixes() -> list[Path]:
    """Install prefixes to search: ``AMENT_PREFIX_PATH`` entries, then this interpreter's venv."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for extra in (Path(sys.prefix), Path(sys.base_prefix)):
        if extra not in prefixes:
            prefixes.append(extra)
    return prefixes


def interface_file(type_name: str, suffix: str = '.msg') -> Path:
    """Path of the ``share/<pkg>/<namespace>/<Type><suffix>`` file of ``type_name``."""
    parts = TypeName.parse(type_name)
    for prefix in share_prefixes():
        candidate = prefix / 'share' / parts.package / parts.namespace / (parts.name + suffix)
        if candidate.is_file():
            return candidate
    raise MessageDefinitionError(
        f'no {parts.name}{suffix} for {type_name!r} under share/{parts.package}/'
        f'{parts.namespace} of any prefix in AMENT_PREFIX_PATH or {sys.prefix}')


@functools.lru_cache(maxsize=256)
def msg_text(type_name: str) -> str:
    """The ``.msg`` file of ``type_name`` byte for byte (decoded as UTF-8, newlines kept)."""
    return interface_file(type_name).read_bytes().decode('utf-8')


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, as rosbag2 finds them, sorted and unique.

    Types without a package are in ``package`` (``Pose`` in geometry_msgs is
    ``geometry_msgs/Pose``); names are kept as written (``std_msgs/Header``, no ``/msg/``).
    """
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.lru_cache(maxsize=256)
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` schema text rosbag2 Jazzy writes for ``type_name``."""
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f'dependencies of {type_name!r} nest too deep at {name}')
        text = msg_text(name)
        result = text
        for dep in msg_dependencies(text, TypeName.parse(name).package):
            if dep not in seen:
                seen.add(dep)
                result += '\n' + DELIMITER + f'MSG: {dep}\n' + append(dep, depth - 1)
        return result

    return append(type_name, 50)


def normalize_type_name(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    return TypeName.parse(type_name).full


@functools.lru_cache(maxsize=256)
def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash from the wheel's ``<Type>.json``, or '' if it has none."""
    full = normalize_type_name(type_name)
    try:
        path = interface_file(full, '.json')
    except MessageDefinitionError:
        return ''
    try:
        hashes = json.loads(path.read_text()).get('type_hashes', [])
    except (OSError, ValueError):
        return ''
    for entry in hashes:
        if entry.get('type_name') == full:
            return str(entry.get('hash_string', ''))
    return ''
