"""The ros2msg schema text equals rosbag2 Jazzy's rule, built here independently.

The reference for each type lists its dependencies in the order rosbag2 emits them (read off
the .msg files by hand: depth-first, each type's dependencies sorted, each written once) and
concatenates the installed .msg files with the rosbag2 delimiter.
"""

from pathlib import Path
import sys

import pytest
from sgi_recording import msg_definitions
from sgi_recording.msg_definitions import (
    MessageDefinitionError,
    full_definition,
    msg_dependencies,
    type_description_hash,
)

SHARE = Path(sys.prefix) / 'share'

REFERENCE_ORDER = {
    'sensor_msgs/msg/Imu': ['geometry_msgs/Quaternion', 'geometry_msgs/Vector3',
                            'std_msgs/Header', 'builtin_interfaces/Time'],
    'sensor_msgs/msg/BatteryState': ['std_msgs/Header', 'builtin_interfaces/Time'],
    'diagnostic_msgs/msg/DiagnosticArray': [
        'diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue', 'std_msgs/Header',
        'builtin_interfaces/Time'],
    'std_msgs/msg/String': [],
    'sensor_msgs/msg/TimeReference': ['builtin_interfaces/Time', 'std_msgs/Header'],
    'geometry_msgs/msg/PoseStamped': ['geometry_msgs/Pose', 'geometry_msgs/Point',
                                      'geometry_msgs/Quaternion', 'std_msgs/Header',
                                      'builtin_interfaces/Time'],
    'rosgraph_msgs/msg/Clock': ['builtin_interfaces/Time'],
}


def _file_text(type_name: str) -> str:
    package, *middle, name = type_name.split('/')
    return (SHARE / package / 'msg' / f'{name}.msg').read_bytes().decode()


def _reference(type_name: str) -> str:
    text = _file_text(type_name)
    for dep in REFERENCE_ORDER[type_name]:
        text += '\n' + '=' * 80 + '\n' + f'MSG: {dep}\n' + _file_text(dep)
    return text


@pytest.mark.parametrize('type_name', sorted(REFERENCE_ORDER))
def test_schema_text_equals_rosbag2_rule(type_name):
    assert full_definition(type_name) == _reference(type_name)


def test_short_type_name_gives_same_text():
    assert full_definition('sensor_msgs/Imu') == full_definition('sensor_msgs/msg/Imu')


@pytest.mark.parametrize('type_name', sorted(REFERENCE_ORDER))
def test_schema_parses_in_rosbags_like_its_jazzy_store(type_name):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    jazzy = get_typestore(Stores.ROS2_JAZZY)
    parsed = get_types_from_msg(full_definition(type_name), type_name)
    for name, (consts, fields) in parsed.items():
        ref_consts, ref_fields = jazzy.fielddefs[name]
        assert [f[0] for f in fields] == [f[0] for f in ref_fields], name
        assert sorted(c[0] for c in consts) == sorted(c[0] for c in ref_consts), name


def test_dependency_scan_handles_the_msg_grammar():
    text = (
        '# comment with Words that look like types\n'
        'uint8 CONST_A = 3   # constant\n'
        'string<=10 bounded_name\n'
        'string NAME_DEFAULT "x y"\n'
        'int32[] dynamic\n'
        'float64[3] fixed\n'
        'Thing[<=4] bounded_things\n'
        'other_pkg/Other other  # another package\n'
        '  Nested indented\n'
        'wstring wide\n'
        'bool flag true\n')
    assert msg_dependencies(text, 'my_pkg') == [
        'my_pkg/Nested', 'my_pkg/Thing', 'other_pkg/Other']


def test_custom_package_on_ament_prefix_path(tmp_path, monkeypatch):
    msg_dir = tmp_path / 'share' / 'sgi_test_msgs' / 'msg'
    msg_dir.mkdir(parents=True)
    (msg_dir / 'Outer.msg').write_text('# outer\nInner[2] pair\nstd_msgs/Header header\n')
    (msg_dir / 'Inner.msg').write_text('float32 x 1.5\nstring<=4 tag\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    msg_definitions.msg_text.cache_clear()
    msg_definitions.full_definition.cache_clear()
    text = full_definition('sgi_test_msgs/msg/Outer')
    sep = '\n' + '=' * 80 + '\n'
    assert text == ('# outer\nInner[2] pair\nstd_msgs/Header header\n'
                    + sep + 'MSG: sgi_test_msgs/Inner\nfloat32 x 1.5\nstring<=4 tag\n'
                    + sep + 'MSG: std_msgs/Header\n' + _file_text('std_msgs/msg/Header')
                    + sep + 'MSG: builtin_interfaces/Time\n'
                    + _file_text('builtin_interfaces/msg/Time'))


def test_unknown_type_is_a_typed_error():
    with pytest.raises(MessageDefinitionError, match='NoSuchType'):
        full_definition('sensor_msgs/msg/NoSuchType')
    with pytest.raises(MessageDefinitionError, match='not pkg/Type'):
        full_definition('not a type')


def test_type_hash_comes_from_the_wheel_json():
    import json

    ref = json.loads((SHARE / 'sensor_msgs' / 'msg' / 'Imu.json').read_text())
    assert type_description_hash('sensor_msgs/msg/Imu') == ref['type_hashes'][0]['hash_string']
    assert type_description_hash('sensor_msgs/msg/Imu').startswith('RIHS01_')
