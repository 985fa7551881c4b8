"""Release interlocks: each refusal on its own, and a release that cannot happen twice."""

import json

import pytest
from sgi_release.errors import InterlockRefused, TrialConfigError
from sgi_release.interlocks import (
    FOREIGN,
    GYRO,
    IMU_SILENT,
    MAGNET,
    RECORDER,
    TRIAL_RUNNING,
    GyroBiasRecord,
    InterlockConfig,
    ReleaseInterlocks,
    boot_id_of_time_reference,
    foreign_publishers,
    parse_gyro_bias,
    parse_recorder_status,
)

S = 1_000_000_000


def ready(now_ns: int = 10 * S) -> ReleaseInterlocks:
    """Everything in order at ``now_ns``: held at 5 s, calibrated at 6 s, recording."""
    locks = ReleaseInterlocks()
    locks.on_hold(5 * S)
    locks.on_gyro_bias(GyroBiasRecord('5f3a9c1e', 6 * S))
    locks.on_imu_boot_id('5f3a9c1e')
    locks.on_imu(now_ns - S // 100)
    locks.on_recorder_status(True, now_ns - S // 2)
    return locks


def kinds(locks: ReleaseInterlocks, now_ns: int = 10 * S) -> list[str]:
    return [r.interlock for r in locks.refusals(now_ns)]


def test_all_conditions_met_allows_the_release():
    locks = ready()
    assert kinds(locks) == []
    locks.check_release(10 * S)


def test_no_hold_since_start_refuses():
    locks = ready()
    locks.holding = False
    locks.last_hold_ns = None
    assert kinds(locks) == [MAGNET]
    with pytest.raises(InterlockRefused, match='no magnet/hold'):
        locks.check_release(10 * S)


def test_imu_never_seen_and_imu_silent_refuse():
    locks = ReleaseInterlocks()
    locks.on_hold(5 * S)
    assert IMU_SILENT in kinds(locks)
    locks = ready()
    locks.on_imu(9 * S)  # 1 s ago, timeout 0.5 s
    refusal = locks.refusals(10 * S)
    assert [r.interlock for r in refusal] == [IMU_SILENT]
    assert '1.000 s ago' in refusal[0].reason


def test_calibration_older_than_the_hold_refuses():
    locks = ready()
    locks.on_hold(7 * S)  # a new intruder hung after the calibration at 6 s
    assert kinds(locks) == [GYRO]
    assert 'older than the last hold' in str(locks.refusals(10 * S)[0])


def test_calibration_from_another_boot_refuses():
    locks = ready()
    locks.on_imu_boot_id('00c0ffee')  # the intruder rebooted: its bias is gone
    refusal = locks.refusals(10 * S)
    assert [r.interlock for r in refusal] == [GYRO]
    assert '5f3a9c1e' in refusal[0].reason and '00c0ffee' in refusal[0].reason


def test_no_calibration_at_all_refuses():
    locks = ReleaseInterlocks()
    locks.on_hold(5 * S)
    locks.on_imu(10 * S)
    locks.on_recorder_status(True, 10 * S)
    assert kinds(locks) == [GYRO]


@pytest.mark.parametrize('recording', [False, None])
def test_recorder_not_recording_refuses(recording):
    locks = ready()
    locks.on_recorder_status(recording, 10 * S)
    assert kinds(locks) == [RECORDER]


def test_stale_recorder_status_refuses():
    locks = ready()
    locks.on_recorder_status(True, 5 * S)
    assert kinds(locks) == [RECORDER]


def test_release_cannot_happen_twice_even_with_switches_off():
    locks = ReleaseInterlocks(InterlockConfig(
        require_magnet_holding=False, require_imu=False, require_gyro_calibration=False,
        require_recording=False))
    locks.on_hold(5 * S)
    locks.check_release(10 * S)
    locks.on_release()
    with pytest.raises(InterlockRefused) as info:
        locks.check_release(10 * S)
    assert info.value.interlock == TRIAL_RUNNING
    assert locks.end_trial() is True
    with pytest.raises(InterlockRefused) as info:
        locks.check_release(11 * S)
    assert info.value.interlock == MAGNET  # ended, but nothing hangs on the magnet
    assert locks.on_hold(12 * S) is False
    locks.check_release(13 * S)


def test_a_new_hold_ends_the_running_trial():
    locks = ready()
    locks.on_release()
    assert kinds(locks) == [TRIAL_RUNNING]
    assert locks.on_hold(11 * S) is True
    assert locks.trial_running is False


def test_switches_disable_each_interlock():
    locks = ReleaseInterlocks(InterlockConfig(
        require_magnet_holding=False, require_imu=False, require_gyro_calibration=False,
        require_recording=False))
    assert kinds(locks) == []


def test_several_refusals_are_all_named():
    locks = ReleaseInterlocks()
    with pytest.raises(InterlockRefused) as info:
        locks.check_release(S)
    text = str(info.value)
    for kind in (MAGNET, IMU_SILENT, GYRO, RECORDER):
        assert kind in text


def test_parsers():
    record = parse_gyro_bias(json.dumps({'boot_id': 'ab', 'bias_counts': [1, 2, 3],
                                         'stamp_ns': 42}))
    assert record == GyroBiasRecord('ab', 42)
    with pytest.raises(InterlockRefused):
        parse_gyro_bias('{"boot_id": "ab"}')
    assert parse_recorder_status('{"recording": true, "bag": "x"}') is True
    assert parse_recorder_status('{"recording": "yes"}') is None
    assert parse_recorder_status('not json') is None


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), float('inf')])
def test_bad_timeouts_rejected(bad):
    with pytest.raises(TrialConfigError, match='imu_silence_timeout_s'):
        InterlockConfig(imu_silence_timeout_s=bad).validate()


def test_a_foreign_publisher_refuses_and_its_topic_must_be_renewed_by_the_owner():
    locks = ready()
    locks.on_publishers('recorder/status', ['/test_node'])
    assert kinds(locks) == [FOREIGN, RECORDER]
    assert 'recorder/status is also published by /test_node' in str(locks.refusals(10 * S)[0])
    locks.on_publishers('recorder/status', [])   # gone: the stray's "recording" is forgotten
    assert kinds(locks) == [RECORDER]
    locks.on_recorder_status(True, 10 * S)
    assert kinds(locks) == [] and locks.foreign_seen == 1
    locks.on_publishers('imu/data_raw', ['/bag_play'])
    locks.on_publishers('imu/data_raw', [])
    assert kinds(locks) == [IMU_SILENT]


def test_owners_and_boot_ids_of_the_bridge_records():
    assert foreign_publishers([('/', 'bridge_node'), ('/rig1', 'bag_play'), ('/', 'x')],
                              ('bridge_node', 'sim_node')) == ['/rig1/bag_play', '/x']
    assert boot_id_of_time_reference('5f3a9c1e:1234') == '5f3a9c1e'
    for bad in ('', 'unknown:3', 'abc', 'abc:x', None):
        assert boot_id_of_time_reference(bad) is None
