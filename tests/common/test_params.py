"""sgi_common.params: one ParamSpec, one check, one documentation table (no ROS)."""

from __future__ import annotations

import math

import pytest
from sgi_common.errors import SgiError
from sgi_common.params import (
    ParamSpec,
    ParamValueError,
    by_name,
    check,
    check_all,
    defaults,
    markdown_table,
    type_name,
)

PERIOD = ParamSpec('period_s', 0.5, 'Period of the status', 's', 0.05, 60.0)
DUTY = ParamSpec('duty', 1.0, 'Pump duty', '', 0.0, 1.0, min_exclusive=True)
COUNT = ParamSpec('samples', 256, 'Readings averaged', 'samples', 16, 2048)
MODE = ParamSpec('mode', 'threshold', 'Controller mode', choices=('off', 'threshold', 'on'),
                 dynamic_typing=True,
                 convert=lambda v: ('on' if v else 'off') if isinstance(v, bool) else v)
URL = ParamSpec('device_url', 'http://127.0.0.1:8080', 'Board URL', read_only=True,
                validator=lambda v: None if v.startswith('http://') else 'scheme must be http')
OFFSET = ParamSpec('offset_m', [0.0, -0.01], 'Sensor offset [x, y]', 'm', -0.05, 0.05,
                   length=2)
TOPICS = ParamSpec('topics', [], 'Topics to record', element_type=str)
FLAG = ParamSpec('latch', True, 'Latch the pump')


def test_accepted_values_come_back_typed():
    assert check(PERIOD, 1) == 1.0 and isinstance(check(PERIOD, 1), float)
    assert check(COUNT, 16) == 16 and check(COUNT, 2048) == 2048
    assert check(DUTY, 1.0) == 1.0
    assert check(MODE, True) == 'on' and check(MODE, False) == 'off'
    assert check(OFFSET, (0.01, 0)) == [0.01, 0.0]
    assert check(TOPICS, ['imu/data_raw']) == ['imu/data_raw']
    assert check(FLAG, False) is False


@pytest.mark.parametrize('spec, value, words', [
    (PERIOD, float('nan'), 'finite'),
    (PERIOD, math.inf, 'finite'),
    (PERIOD, 0.01, '0.05 <= x <= 60 s'),
    (PERIOD, 'fast', 'type'),
    (PERIOD, True, 'must be a float'),
    (DUTY, 0.0, '0 < x <= 1'),
    (COUNT, 2.5, 'must be a int'),
    (COUNT, 4096, '16 <= x <= 2048 samples'),
    (MODE, 'sometimes', 'off | threshold | on'),
    (MODE, 3, 'must be a str'),
    (URL, 'ftp://x', 'scheme must be http'),
    (OFFSET, [0.0], 'needs 2 elements'),
    (OFFSET, [0.0, 0.2], '-0.05 <= x <= 0.05 m'),
    (OFFSET, 0.1, 'list of float'),
    (TOPICS, ['a', 3], 'must be a str'),
    (FLAG, 'yes', 'must be a bool'),
])
def test_refusals_name_the_parameter_the_value_and_the_reason(spec, value, words):
    with pytest.raises(ParamValueError) as caught:
        check(spec, value)
    error = caught.value
    assert error.name == spec.name and error.value is value
    assert spec.name in str(error) and repr(value) in str(error), str(error)
    assert words in error.reason, error.reason
    assert isinstance(error, SgiError) and isinstance(error, ValueError)


def test_table_helpers():
    specs = (PERIOD, COUNT, MODE)
    assert defaults(specs) == {'period_s': 0.5, 'samples': 256, 'mode': 'threshold'}
    assert list(by_name(specs)) == ['period_s', 'samples', 'mode']
    with pytest.raises(ValueError, match='period_s'):
        by_name((PERIOD, PERIOD))
    accepted = check_all(specs, {'period_s': 2, 'use_sim_time': True})
    assert accepted == {'period_s': 2.0, 'use_sim_time': True}
    with pytest.raises(ParamValueError, match='samples'):
        check_all(specs, {'samples': 1})
    assert [type_name(s) for s in (PERIOD, COUNT, MODE, OFFSET, TOPICS, FLAG)] == [
        'double', 'int', 'string', 'double[]', 'string[]', 'bool']


def test_bad_tables_fail_at_definition():
    with pytest.raises(TypeError, match='element_type'):
        ParamSpec('topics', [], 'no element type')
    with pytest.raises(TypeError, match='min_value'):
        ParamSpec('x', 1.0, 'inverted', min_value=2.0, max_value=1.0)
    with pytest.raises(TypeError, match='parameter type'):
        ParamSpec('x', None, 'no type')


def test_markdown_table_rows():
    table = markdown_table((PERIOD, DUTY, MODE, URL, OFFSET))
    lines = table.splitlines()
    assert lines[0] == '| name | type | default | unit | range / choices | description |'
    assert lines[2] == ('| `period_s` | double | `0.5` | s | 0.05 <= x <= 60 | '
                        'Period of the status |')
    assert lines[3] == '| `duty` | double | `1.0` |  | 0 < x <= 1 | Pump duty |'
    assert '| off \\| threshold \\| on |' in lines[4]
    assert lines[5].endswith('Board URL (read-only) |')
    assert '`[0.0, -0.01]`' in lines[6] and '| m |' in lines[6]
    assert table.endswith('\n') and len(lines) == 7
