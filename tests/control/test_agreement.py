"""sgi_common.control.agreement: the onboard check of the firmware's trigger (no ROS)."""

from __future__ import annotations

import math

from sgi_common.control.agreement import DEVICE_MATCH_TIMEOUT_S, OnboardAgreement
from sgi_common.control.rule import TriggerEvent

PERIOD_NS = 2_000_000  # 500 Hz
T0_NS = 10_000_000_000


def _stream(agreement: OnboardAgreement, count: int, trigger_at: int | None = None) -> None:
    for k in range(count):
        omega = 2.0 if trigger_at is not None and k >= trigger_at else 0.1
        agreement.on_sample(T0_NS + k * PERIOD_NS, omega)


def _record(k: int) -> dict:
    return {'seq': 100 + k, 't_us': 5_000 + k, 'stamp_ns': T0_NS + k * PERIOD_NS,
            'boot_id': 'b007'}


def _own(k: int, shift_ns: int = 0) -> TriggerEvent:
    stamp_s = (T0_NS + k * PERIOD_NS + shift_ns) * 1e-9
    return TriggerEvent(None, stamp_s, None, 2.0, math.degrees(2.0))


def test_same_sample_agrees_once_with_the_device_stamp_exact_and_omega_from_the_stream():
    agreement = OnboardAgreement()
    _stream(agreement, 50, trigger_at=20)
    assert agreement.sample_period_s() == PERIOD_NS * 1e-9
    assert agreement.on_device_record(_record(20), received_s=1.0)
    assert not agreement.on_device_record(_record(30), received_s=1.1)  # first one kept
    verdict = agreement.evaluate(_own(20, shift_ns=900_000), now_s=1.0,
                                 release_stamp_s=T0_NS * 1e-9)
    assert verdict is not None and verdict.agrees and agreement.agreement is True
    assert verdict.device_stamp_ns == T0_NS + 20 * PERIOD_NS
    assert verdict.controller_stamp_ns == T0_NS + 20 * PERIOD_NS + 900_000
    assert verdict.event.seq == 120 and verdict.event.omega_rad_s == 2.0
    assert math.isclose(verdict.event.t0_s, 20 * PERIOD_NS * 1e-9)
    assert agreement.evaluate(_own(20), now_s=2.0, release_stamp_s=None) is None  # once


def test_more_than_half_a_period_apart_disagrees():
    agreement = OnboardAgreement()
    _stream(agreement, 50, trigger_at=20)
    agreement.on_device_record(_record(20), received_s=1.0)
    verdict = agreement.evaluate(_own(21), now_s=1.0, release_stamp_s=None)
    assert verdict is not None and not verdict.agrees and verdict.event.t0_s is None


def test_no_own_trigger_waits_until_later_samples_or_the_timeout():
    agreement = OnboardAgreement()
    _stream(agreement, 21)
    agreement.on_device_record(_record(20), received_s=1.0)
    assert agreement.evaluate(None, now_s=1.0, release_stamp_s=None) is None
    _stream(agreement, 22)  # the stream goes on: later samples than the device's
    verdict = agreement.evaluate(None, now_s=1.0, release_stamp_s=None)
    assert verdict is not None and not verdict.agrees and verdict.controller_stamp_ns is None

    blind = OnboardAgreement()
    blind.on_device_record(_record(20), received_s=1.0)
    assert blind.evaluate(None, now_s=1.0 + DEVICE_MATCH_TIMEOUT_S, release_stamp_s=None) \
        is None
    verdict = blind.evaluate(None, now_s=1.01 + DEVICE_MATCH_TIMEOUT_S, release_stamp_s=None)
    assert verdict is not None and not verdict.agrees
    assert math.isnan(verdict.event.omega_rad_s)  # its sample never reached us
    assert blind.sample_period_s() == 0.002


def test_reset_forgets_the_trial_not_the_stream():
    agreement = OnboardAgreement()
    _stream(agreement, 30, trigger_at=20)
    agreement.on_device_record(_record(20), received_s=1.0)
    assert agreement.evaluate(_own(20), 1.0, None).agrees
    agreement.reset()
    assert agreement.agreement is None and not agreement.has_record
    assert agreement.last_stamp_ns == T0_NS + 29 * PERIOD_NS
    assert agreement.on_device_record(_record(25), received_s=2.0)
