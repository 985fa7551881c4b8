"""The JSON records of the String topics: round trips, and a bad field named with its value."""

import json

import pytest
from sgi_common.condition import SideWall, TrialCondition
from sgi_common.records import (
    ControllerState,
    ControllerTrigger,
    DeviceTrigger,
    GyroBias,
    MetadataRecord,
    RecordError,
    RecorderStatus,
    ReleaseReply,
    TrialEvent,
    condition_from_record,
    condition_record,
)


def test_round_trips():
    records = [
        TrialEvent('t1', 'release', 123),
        RecorderStatus(True, '/bags/b0', 10, 1, ('trial_condition',)),
        ControllerTrigger(0.14, 5, 7, 1.2, 70.1, 'onboard', 'device', True,
                          {'controller_stamp_ns': 5, 'device_t_us': 9, 'boot_id': 'ab'}),
        DeviceTrigger(7, 9, 5, 'ab'),
        GyroBias('ab', (1, -2, 3), 42),
        ReleaseReply(100, 7, 'ab', 2000),
        ControllerState(True, 'threshold', 'offboard', 1.0, 'threshold 70 deg/s duty 1 latch',
                        {'mode': 'threshold', 'omega_start_dps': 70.0}, None, 0.25, True, None),
    ]
    for record in records:
        assert type(record).from_json(record.to_json()) == record


def test_the_controller_trigger_keeps_unknown_keys_and_nulls_non_finite_rates():
    trigger = ControllerTrigger(None, 5, None, float('nan'), float('inf'), 'offboard',
                                'controller')
    data = json.loads(trigger.to_json())
    assert data['omega_rad_s'] is None and data['t0_s'] is None and data['agrees'] is None
    newer = ControllerTrigger.from_json(json.dumps({**data, 'future_key': 1}))
    assert newer.extra == {'future_key': 1}


@pytest.mark.parametrize('cls, text, field', [
    (TrialEvent, '{"trial_id": "t", "step": "x"}', 'stamp_ns'),
    (TrialEvent, '{"trial_id": "t", "step": "x", "stamp_ns": 1.5}', 'stamp_ns'),
    (RecorderStatus, '{"recording": "yes"}', 'recording'),
    (RecorderStatus, '{"recording": true, "metadata": [1]}', 'metadata'),
    (DeviceTrigger, '{"seq": 1, "t_us": 2, "stamp_ns": true}', 'stamp_ns'),
    (GyroBias, '{"boot_id": "ab"}', 'stamp_ns'),
    (ReleaseReply, '{"t_us": 5}', 'stamp_ns'),
    (ReleaseReply, 'not json', '<text>'),
    (ReleaseReply, 'null', '<text>'),
    (ControllerState, '{"armed": true, "mode": "off", "placement": "onboard", '
                      '"pump_duty": 0.0, "condition": "off", "config": []}', 'config'),
])
def test_a_bad_record_names_the_field(cls, text, field):
    with pytest.raises(RecordError, match=f'{cls.NAME}.{field}') as info:
        cls.from_json(text)
    assert info.value.field == field


def test_condition_record_is_flat_strings_and_reads_back():
    c = TrialCondition(ballast_units=1, mode='off', side_wall='right')
    record = condition_record('t7', c).to_record()
    assert record['name'] == 'trial_condition' and record['trial_id'] == 't7'
    assert record['ballast_units'] == '1' and record['side_wall'] == 'right'
    assert all(isinstance(v, str) for v in record.values())
    assert condition_from_record(record) == c
    # A bag written before walls had a side and before duty and gap were recorded.
    old = {'name': 'trial_condition', 'trial_id': 't', 'ballast_units': '0', 'mode': 'off',
           'omega_start_dps': '70.0', 'placement': 'offboard', 'side_wall': 'true'}
    assert condition_from_record(old).side_wall is SideWall.LEFT
    with pytest.raises(RecordError, match='trial_condition.mode'):
        condition_from_record({**old, 'mode': 'sometimes'})


def test_metadata_values_must_be_strings():
    with pytest.raises(RecordError, match='ballast_units'):
        MetadataRecord('trial_condition', {'ballast_units': 2})
    with pytest.raises(RecordError, match='name'):
        MetadataRecord.from_json('{"bag": "x"}')
