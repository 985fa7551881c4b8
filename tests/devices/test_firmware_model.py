"""The pure firmware models follow the contract (1.1), rule by rule, with a hand-moved clock.

Every time is the board's own microseconds since boot, passed in; nothing sleeps. The HTTP
emulators and the simulation's virtual boards run these same models (their own tests check
the wiring), so each rule is pinned here once.
"""

from __future__ import annotations

import math

import pytest
from sgi_common.firmware import (
    FirmwareValueError,
    IntruderFirmware,
    IntruderFirmwareConfig,
    ReleaseFirmware,
)
from sgi_common.firmware.wire import U32_MODULUS

PERIOD_US = 2000  # 500 Hz
LSB = 65.5  # 500 deg/s full scale
AT_REST = (0, 8192, 0)


class Board:
    """An intruder model and its clock: samples every 2 ms, requests at the current time."""

    def __init__(self, **kwargs) -> None:
        config = kwargs.pop('config', None)
        self.fw = IntruderFirmware('5f3a9c1e', config, **kwargs)
        self.now_us = 0

    def samples(self, n: int, gz_dps: float = 0.0, gyro=(0, 0), jitter=None) -> list:
        """Take ``n`` samples at rest (``gz_dps`` about z); returns the outcomes."""
        out = []
        for k in range(n):
            gz = round(gz_dps * LSB) + (0 if jitter is None else jitter(k))
            out.append(self.fw.take_sample(self.now_us, AT_REST, (gyro[0], gyro[1], gz),
                                           PERIOD_US / 1e6))
            self.now_us += PERIOD_US
        return out

    def wait_ms(self, ms: float) -> None:
        """Let time pass with the IMU sampling (as the firmware's main loop does)."""
        self.samples(round(ms * 1000 / PERIOD_US))


def _ok(reply):
    status, body = reply
    assert status == 200 and body['ok'] is True, reply
    return body


def _refused(reply, status: int, text: str) -> dict:
    got, body = reply
    assert got == status and body['ok'] is False and text in body['error'], reply
    return body


# -- info, t_us, seq, ring --------------------------------------------------------------------
def test_info_reports_contract_1_1():
    board = Board(t_us_start=4012345678)
    body = _ok(board.fw.info(0))
    assert body['device'] == 'sgi-intruder' and body['fw'].startswith('1.1.')
    assert body['boot_id'] == '5f3a9c1e' and body['t_us'] == 4012345678
    assert body['imu'] == {'model': 'MPU-6050', 'rate_hz': 500, 'gyro_fs_dps': 500,
                           'accel_fs_g': 4, 'gyro_lsb_per_dps': 65.5,
                           'accel_lsb_per_g': 8192.0, 'gyro_bias_counts': [0, 0, 0]}
    assert body['battery_v'] == 8.6 and body['pump_duty'] == 0.0
    assert body['pump_lease_ms_left'] == 0 and 'pump_lease_expired_t_us' not in body
    assert body['autonomous'] == {'enabled': False, 'omega_start_dps': 70.0, 'duty': 1.0,
                                  'latch': True, 'triggered': None, 'max_on_ms': None,
                                  'max_on_expired': False}


def test_t_us_wraps_at_2_pow_32_and_seq_counts_every_sample():
    board = Board(t_us_start=U32_MODULUS - 3000)
    rows = [outcome.row for outcome in board.samples(4)]
    assert [r[0] for r in rows] == [0, 1, 2, 3]
    assert [r[1] for r in rows] == [U32_MODULUS - 3000, U32_MODULUS - 1000, 1000, 3000]
    assert _ok(board.fw.info(board.now_us))['t_us'] == 5000


def test_samples_after_max_newest_dropped_and_409():
    board = Board(config=IntruderFirmwareConfig(buffer_len=16))
    fw = board.fw
    empty = _ok(fw.samples(0))
    assert empty['samples'] == [] and empty['last_seq'] == -1
    board.samples(10)
    newest = _ok(fw.samples(board.now_us, max_count='3'))
    assert [r[0] for r in newest['samples']] == [7, 8, 9] and newest['last_seq'] == 9
    assert newest['columns'] == ['seq', 't_us', 'ax', 'ay', 'az', 'gx', 'gy', 'gz']
    nothing_new = _ok(fw.samples(board.now_us, after='9'))
    assert nothing_new['samples'] == [] and nothing_new['last_seq'] == 9
    board.samples(20)  # seq 10..29; the ring keeps 14..29
    lost = _ok(fw.samples(board.now_us, after='5', max_count='4'))
    assert [r[0] for r in lost['samples']] == [14, 15, 16, 17] and lost['dropped'] == 8
    assert lost['last_seq'] == 17
    ahead = _refused(fw.samples(board.now_us, after='30'), 409, 'ahead')
    assert ahead['boot_id'] == '5f3a9c1e'
    for after, max_count, text in (('-1', None, 'after'), ('x', None, 'after'),
                                   (str(U32_MODULUS), None, 'after'), (None, '0', 'max'),
                                   (None, '1025', 'max'), (None, 'many', 'max')):
        _refused(fw.samples(board.now_us, after, max_count), 400, text)


def test_reboot_restarts_seq_clears_bias_and_autonomous_keeps_the_battery():
    board = Board(battery_v=8.0)
    fw = board.fw
    board.samples(5)
    _ok(fw.autonomous(board.now_us, {'enabled': True}))
    fw.reboot('0c77d2a1', t_us_start=0)
    body = _ok(fw.info(0))
    assert body['boot_id'] == '0c77d2a1' and body['autonomous']['enabled'] is False
    assert fw.next_seq == 0 and body['pump_duty'] == 0.0
    assert fw.battery_v == pytest.approx(8.0, abs=1e-5)  # kept, not recharged
    _refused(fw.samples(0, after='4'), 409, 'ahead')


# -- calibration --------------------------------------------------------------------------------
def test_calibration_averages_the_next_samples_and_applies_from_the_last_one():
    board = Board()
    fw = board.fw
    calibration = fw.calibrate(board.now_us, {'samples': 16})
    assert not calibration.done and fw.calibrating
    outcomes = board.samples(16, gyro=(30, -20), jitter=lambda k: 40 + (k % 3) - 1)
    assert calibration.reply == (200, {'ok': True, 'gyro_bias_counts': [30, -20, 40]})
    assert outcomes[-1].calibrations == (calibration,)
    assert outcomes[-1].row[5:] == (0, 0, 39 - 40)  # the new bias already on this sample
    assert outcomes[-2].row[5] == 30  # the old bias (none) on the one before
    assert _ok(fw.info(board.now_us))['imu']['gyro_bias_counts'] == [30, -20, 40]


def test_calibration_while_moving_is_409_and_keeps_the_old_bias():
    board = Board()
    fw = board.fw
    first = fw.calibrate(0, {'samples': 16})
    board.samples(16, gyro=(5, 5))
    assert first.reply[0] == 200
    moving = fw.calibrate(board.now_us, {'samples': 16})
    # +-3 deg/s about z: the standard deviation is 3 deg/s > 2 deg/s.
    board.samples(16, jitter=lambda k: round((-1) ** k * 3 * LSB))
    _refused(moving.reply, 409, 'moving')
    assert moving.moving and moving.std_dps[2] == pytest.approx(3.0, rel=0.01)
    assert fw.gyro_bias_counts == (5, 5, 0)
    # Just under the limit is at rest.
    still = fw.calibrate(board.now_us, {'samples': 16})
    board.samples(16, jitter=lambda k: round((-1) ** k * 1.9 * LSB))
    assert still.reply[0] == 200


def test_calibration_refusals():
    board = Board()
    for samples in (15, 2049, 'x', 256.0, True):
        calibration = board.fw.calibrate(0, {'samples': samples})
        assert calibration.done
        _refused(calibration.reply, 400, 'samples')
    _refused(board.fw.calibrate(0, [1]).reply, 400, 'JSON object')
    assert not board.fw.calibrating
    pending = board.fw.calibrate(0, {})  # default 256 samples
    board.samples(10)
    board.fw.reboot('0c77d2a1')
    _refused(pending.reply, 409, 'rebooted')


# -- pump and its lease -------------------------------------------------------------------------
def test_pump_without_lease_runs_until_told_otherwise():
    board = Board()
    body = _ok(board.fw.pump(0, {'duty': 0.8}))
    assert body == {'ok': True, 'pump_duty': 0.8, 't_us': 0, 'lease_ms_left': 0}
    board.wait_ms(20_000)
    assert board.fw.pump_duty == 0.8


@pytest.mark.parametrize('body, text', [
    ({'duty': 1.5}, 'duty'), ({'duty': -0.1}, 'duty'), ({'duty': 'on'}, 'duty'),
    ({'duty': True}, 'duty'), ({}, 'duty'), ({'duty': math.nan}, 'duty'),
    ({'duty': 0.5, 'lease_ms': 49}, 'lease_ms'), ({'duty': 0.5, 'lease_ms': 10001}, 'lease_ms'),
    ({'duty': 0.5, 'lease_ms': 500.5}, 'lease_ms'), ({'duty': 0.5, 'lease_ms': 500.0}, 'lease_ms'),
    ({'duty': 0.5, 'lease_ms': math.inf}, 'lease_ms'), ({'duty': 0.5, 'lease_ms': '500'},
                                                          'lease_ms'),
    ({'duty': 0.5, 'lease_ms': True}, 'lease_ms'),
])
def test_pump_bad_values_are_400_and_change_nothing(body, text):
    board = Board()
    _refused(board.fw.pump(0, body), 400, text)
    assert board.fw.pump_duty == 0.0


def test_pump_lease_expires_renews_and_is_reported_until_the_next_request():
    board = Board(t_us_start=1_000_000)
    fw = board.fw
    reply = _ok(fw.pump(board.now_us, {'duty': 0.8, 'lease_ms': 50}))
    assert reply['lease_ms_left'] == 50 and reply['pump_duty'] == 0.8
    board.wait_ms(30)
    assert _ok(fw.info(board.now_us))['pump_lease_ms_left'] == 20
    # Renewed 30 ms in: runs until 80 ms.
    assert _ok(fw.pump(board.now_us, {'duty': 0.8, 'lease_ms': 50}))['lease_ms_left'] == 50
    board.wait_ms(48)
    assert fw.pump_duty == 0.8
    board.wait_ms(4)  # past 80 ms: the firmware turned the pump off itself
    assert fw.pump_duty == 0.0
    info = _ok(fw.info(board.now_us))
    assert info['pump_duty'] == 0.0 and info['pump_lease_ms_left'] == 0
    assert info['pump_lease_expired_t_us'] == 1_000_000 + 80_000
    samples = _ok(fw.samples(board.now_us, max_count='1'))
    assert samples['pump_duty'] == 0.0 and samples['pump_lease_expired_t_us'] == 1_080_000
    assert fw.counters['pump_lease_expiries'] == 1
    # The next pump request clears the report.
    _ok(fw.pump(board.now_us, {'duty': 0.3}))
    assert 'pump_lease_expired_t_us' not in _ok(fw.info(board.now_us))


def test_pump_lease_expires_between_samples_on_tick():
    board = Board()
    _ok(board.fw.pump(0, {'duty': 1.0, 'lease_ms': 100}))
    board.fw.tick(99_999)
    assert board.fw.pump_duty == 1.0
    board.fw.tick(100_000)
    assert board.fw.pump_duty == 0.0
    assert _ok(board.fw.info(100_000))['pump_lease_expired_t_us'] == 100_000


def test_a_request_without_lease_or_with_duty_0_ends_leasing():
    board = Board()
    fw = board.fw
    _ok(fw.pump(0, {'duty': 0.5, 'lease_ms': 50}))
    assert _ok(fw.pump(0, {'duty': 0.6}))['lease_ms_left'] == 0
    board.wait_ms(200)
    assert fw.pump_duty == 0.6 and 'pump_lease_expired_t_us' not in _ok(fw.info(board.now_us))
    assert _ok(fw.pump(board.now_us, {'duty': 0.0, 'lease_ms': 50}))['lease_ms_left'] == 0
    board.wait_ms(200)
    assert 'pump_lease_expired_t_us' not in _ok(fw.info(board.now_us))


def test_pump_409_while_autonomous_and_below_the_battery_cutoff():
    board = Board(battery_v=6.6, config=IntruderFirmwareConfig(battery_pump_drain_v_per_s=1.0))
    fw = board.fw
    _ok(fw.autonomous(0, {'enabled': True}))
    _refused(fw.pump(0, {'duty': 0.5}), 409, 'autonomous')
    _refused(fw.pump(0, {'duty': 0.5, 'lease_ms': 100}), 409, 'autonomous')
    _ok(fw.autonomous(0, {'enabled': False}))
    _ok(fw.pump(0, {'duty': 1.0, 'lease_ms': 5000}))
    board.wait_ms(150)  # 1 V/s at duty 1: below 6.5 V after 0.1 s
    assert fw.pump_duty == 0.0 and fw.counters['battery_cutoffs'] == 1
    info = _ok(fw.info(board.now_us))
    assert info['battery_v'] < 6.5 and info['pump_lease_ms_left'] == 0
    assert 'pump_lease_expired_t_us' not in info  # a cut-off, not a lease expiry
    _refused(fw.pump(board.now_us, {'duty': 0.5}), 409, 'battery low')
    assert _ok(fw.pump(board.now_us, {'duty': 0.0}))['pump_duty'] == 0.0


def test_battery_drains_with_the_duty_and_is_reported_in_10_mv_steps_rounded_down():
    board = Board(battery_v=8.6, config=IntruderFirmwareConfig(
        battery_pump_drain_v_per_s=0.5, battery_idle_drain_v_per_s=0.01))
    board.wait_ms(1000)
    assert board.fw.battery_v == pytest.approx(8.59, abs=1e-9)
    _ok(board.fw.pump(board.now_us, {'duty': 0.5}))
    board.wait_ms(1000)
    assert board.fw.battery_v == pytest.approx(8.59 - 0.26, abs=1e-9)
    board.fw.set_battery_v(6.5099)
    assert _ok(board.fw.info(board.now_us))['battery_v'] == 6.5
    with pytest.raises(FirmwareValueError, match='battery_v'):
        board.fw.set_battery_v(math.nan)


# -- autonomous mode ---------------------------------------------------------------------------
@pytest.mark.parametrize('body, text', [
    ({}, 'enabled'), ({'enabled': 1}, 'enabled'),
    ({'enabled': True, 'omega_start_dps': 0.0}, 'omega_start_dps'),
    ({'enabled': True, 'omega_start_dps': 500.1}, 'omega_start_dps'),
    ({'enabled': True, 'omega_start_dps': 'x'}, 'omega_start_dps'),
    ({'enabled': True, 'duty': 1.01}, 'duty'), ({'enabled': True, 'latch': 'yes'}, 'latch'),
    ({'enabled': True, 'max_on_ms': 9}, 'max_on_ms'),
    ({'enabled': True, 'max_on_ms': 10001}, 'max_on_ms'),
    ({'enabled': True, 'max_on_ms': 50.0}, 'max_on_ms'),
    ({'enabled': True, 'max_on_ms': False}, 'max_on_ms'),
])
def test_autonomous_bad_values_are_400(body, text):
    board = Board()
    _refused(board.fw.autonomous(0, body), 400, text)
    assert not board.fw.autonomous_enabled


def test_autonomous_triggers_on_the_first_sample_at_the_threshold_and_latches():
    board = Board(t_us_start=100)
    fw = board.fw
    armed = _ok(fw.autonomous(0, {'enabled': True, 'omega_start_dps': 70.0, 'duty': 0.8,
                                  'latch': True}))
    assert armed['autonomous']['enabled'] is True and armed['autonomous']['max_on_ms'] is None
    below = board.samples(3, gz_dps=69.9)
    assert fw.pump_duty == 0.0 and all(o.triggered is None for o in below)
    (at,) = board.samples(1, gz_dps=-70.0)  # |gz|: either direction
    assert at.triggered is not None and (at.triggered.seq, at.triggered.t_us) == (3, 6100)
    assert fw.pump_duty == 0.8
    board.samples(5, gz_dps=0.0)
    assert fw.pump_duty == 0.8  # latched
    info = _ok(fw.info(board.now_us))
    assert info['autonomous']['triggered'] == {'seq': 3, 't_us': 6100}
    assert _ok(fw.samples(board.now_us))['triggered'] == {'seq': 3, 't_us': 6100}
    # Disarm: triggered cleared, the pump the mode turned on is off.
    disarmed = _ok(fw.autonomous(board.now_us, {'enabled': False}))['autonomous']
    assert disarmed['enabled'] is False and disarmed['triggered'] is None
    assert disarmed['omega_start_dps'] == 70.0 and fw.pump_duty == 0.0
    assert _ok(fw.pump(board.now_us, {'duty': 0.3}))['pump_duty'] == 0.3


def test_autonomous_without_latch_turns_off_below_the_threshold_and_on_again():
    board = Board()
    fw = board.fw
    _ok(fw.autonomous(0, {'enabled': True, 'omega_start_dps': 70.0, 'duty': 0.8,
                          'latch': False}))
    first = board.samples(2, gz_dps=80.0)
    assert first[0].triggered.seq == 0 and first[1].triggered is None and fw.pump_duty == 0.8
    board.samples(1, gz_dps=10.0)
    assert fw.pump_duty == 0.0
    board.samples(1, gz_dps=80.0)
    assert fw.pump_duty == 0.8 and fw.triggered.seq == 0  # the first trigger is kept


def test_autonomous_does_not_turn_on_below_the_cutoff():
    board = Board(battery_v=6.4)
    _ok(board.fw.autonomous(0, {'enabled': True}))
    (outcome,) = board.samples(1, gz_dps=100.0)
    assert outcome.triggered is not None and board.fw.pump_duty == 0.0


def test_max_on_ms_turns_the_mode_started_pump_off_whatever_gz_does():
    board = Board()
    fw = board.fw
    _ok(fw.autonomous(0, {'enabled': True, 'duty': 1.0, 'latch': True, 'max_on_ms': 100}))
    assert _ok(fw.info(0))['autonomous']['max_on_ms'] == 100
    board.samples(10, gz_dps=10.0)
    board.samples(1, gz_dps=90.0)  # on at 20 ms
    board.samples(49, gz_dps=90.0)  # up to 118 ms
    assert fw.pump_duty == 1.0
    board.samples(1, gz_dps=90.0)  # 120 ms: 100 ms on
    assert fw.pump_duty == 0.0
    auto = _ok(fw.info(board.now_us))['autonomous']
    assert auto['max_on_expired'] is True and auto['triggered']['seq'] == 10
    board.samples(100, gz_dps=120.0)  # still spinning: the mode stays quiet
    assert fw.pump_duty == 0.0 and fw.counters['max_on_expiries'] == 1
    # Armed again: a new episode.
    _ok(fw.autonomous(board.now_us, {'enabled': True, 'max_on_ms': 10}))
    auto = _ok(fw.info(board.now_us))['autonomous']
    assert auto['max_on_expired'] is False and auto['triggered'] is None
    board.samples(1, gz_dps=120.0)
    assert fw.pump_duty == 1.0
    board.samples(5, gz_dps=120.0)
    assert fw.pump_duty == 0.0


def test_max_on_ms_with_latch_false_and_without_limit():
    board = Board()
    fw = board.fw
    _ok(fw.autonomous(0, {'enabled': True, 'latch': False, 'max_on_ms': 1000}))
    board.samples(10, gz_dps=90.0)
    board.samples(1, gz_dps=0.0)  # off below the threshold before the limit: no expiry
    assert fw.pump_duty == 0.0
    board.wait_ms(2000)
    assert _ok(fw.info(board.now_us))['autonomous']['max_on_expired'] is False
    _ok(fw.autonomous(board.now_us, {'enabled': True}))  # no limit: 1.0 behaviour
    board.samples(1, gz_dps=90.0)
    board.wait_ms(20_000)
    assert fw.pump_duty == 1.0


def test_a_lease_ends_when_the_autonomous_mode_takes_the_pump():
    board = Board()
    fw = board.fw
    _ok(fw.pump(0, {'duty': 0.5, 'lease_ms': 100}))
    _ok(fw.autonomous(0, {'enabled': True, 'duty': 0.9}))
    board.samples(1, gz_dps=90.0)
    assert fw.pump_duty == 0.9
    board.wait_ms(500)
    assert fw.pump_duty == 0.9 and 'pump_lease_expired_t_us' not in _ok(fw.info(board.now_us))


# -- configuration and the release board --------------------------------------------------------
def test_bad_model_configuration_names_the_value():
    with pytest.raises(FirmwareValueError, match='rate_hz=300'):
        IntruderFirmwareConfig(rate_hz=300).validate()
    with pytest.raises(FirmwareValueError, match='buffer_len=8'):
        IntruderFirmware('5f3a9c1e', IntruderFirmwareConfig(buffer_len=8))
    with pytest.raises(FirmwareValueError, match='boot_id'):
        IntruderFirmware('boot')
    with pytest.raises(FirmwareValueError, match='t_us_start'):
        ReleaseFirmware('0c77d2a1', t_us_start=U32_MODULUS)


def test_release_board_magnet_info_and_errors():
    board = ReleaseFirmware('0c77d2a1', t_us_start=U32_MODULUS - 10)
    info = _ok(board.info(5))
    assert info == {'ok': True, 'device': 'sgi-release', 'fw': '1.0.0',
                    'boot_id': '0c77d2a1', 't_us': U32_MODULUS - 5, 'magnet_on': True}
    assert _ok(board.magnet(20, {'on': False})) == {'ok': True, 'magnet_on': False, 't_us': 10}
    for body in ({}, {'on': 0}, {'on': 'off'}, [False]):
        assert board.magnet(30, body)[0] == 400
    assert not board.magnet_on
    board.reboot('1234abcd')
    assert board.magnet_on and _ok(board.info(0))['t_us'] == 0


# -- the wire codecs read what the models write -------------------------------------------------
def test_codecs_decode_the_models_replies_and_a_1_0_board():
    from sgi_common.firmware.wire import (
        WireFormatError,
        decode_intruder_info,
        decode_magnet_reply,
        decode_pump_reply,
        decode_release_info,
        decode_sample_batch,
    )

    board = Board()
    fw = board.fw
    _ok(fw.autonomous(0, {'enabled': True, 'max_on_ms': 500}))
    board.samples(3, gz_dps=80.0)
    info = decode_intruder_info(_ok(fw.info(board.now_us)))
    assert info.contract_1_1 and info.pump_lease_ms_left == 0
    assert info.autonomous.max_on_ms == 500 and info.autonomous.max_on_expired is False
    assert info.autonomous.triggered.seq == 0 and info.pump_duty == 1.0
    batch = decode_sample_batch(_ok(fw.samples(board.now_us)))
    assert [row[0] for row in batch.rows] == [0, 1, 2] and batch.pump_lease_expired_t_us is None
    _ok(fw.autonomous(board.now_us, {'enabled': False}))
    pump = decode_pump_reply(_ok(fw.pump(board.now_us, {'duty': 0.5, 'lease_ms': 300})))
    assert pump.lease_ms_left == 300 and pump.pump_duty == 0.5
    release = ReleaseFirmware('0c77d2a1')
    assert decode_release_info(_ok(release.info(7))).t_us == 7
    assert decode_magnet_reply(_ok(release.magnet(9, {'on': False}))).magnet_on is False
    # A 1.0 board's reply (no 1.1 fields) decodes, the 1.1 fields None.
    old = _ok(fw.info(board.now_us))
    del old['pump_lease_ms_left'], old['autonomous']['max_on_ms']
    del old['autonomous']['max_on_expired']
    old_info = decode_intruder_info(old)
    assert not old_info.contract_1_1 and old_info.autonomous.max_on_ms is None
    # A field of the wrong type names the field, the value and what was expected.
    old['t_us'] = '5'
    with pytest.raises(WireFormatError, match="field 't_us' is '5', expected an integer"):
        decode_intruder_info(old)
    del old['battery_v']
    old['t_us'] = 5
    with pytest.raises(WireFormatError, match="field 'battery_v' missing"):
        decode_intruder_info(old)
