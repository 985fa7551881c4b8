"""The bridge's pump claim book (sgi_bridge.pump_authority) and the driver of its pump thread
(sgi_bridge.pump_lease), time-injected, without ROS or HTTP."""

from __future__ import annotations

import pytest
from sgi_bridge.pump_authority import (
    FOREIGN_PUBLISHER,
    GRAPH_UNSETTLED,
    NOT_CLAIMED,
    PumpAuthority,
)
from sgi_bridge.pump_lease import PumpDriver, PumpRequest
from sgi_common.control.pump_claim import (
    HeartbeatError,
    PumpHeartbeat,
    claim_answer,
    session_from_answer,
)

CONTROLLER = '/rig_a/controller_node'


def claimed(now_s: float = 0.0) -> tuple[PumpAuthority, str]:
    authority = PumpAuthority(heartbeat_timeout_s=0.5)
    session, _ = authority.claim(now_s, {CONTROLLER})
    assert session is not None
    return authority, session


def test_nonzero_refused_without_claim_and_off_always_accepted():
    authority = PumpAuthority(heartbeat_timeout_s=0.5)
    assert authority.judge(1.0, 0.0, {CONTROLLER}, 1, 1) == NOT_CLAIMED
    assert authority.judge(0.0, 0.0, {'/stray'}, 1, 1) is None
    assert authority.refused[NOT_CLAIMED] == 1 and authority.accepted == 1


def test_claimant_accepted_stray_publisher_refused_even_with_the_claim():
    authority, session = claimed()
    authority.heartbeat(PumpHeartbeat(session, CONTROLLER), 0.05)
    assert authority.judge(1.0, 0.1, {CONTROLLER}, 1, 1) is None
    assert authority.judge(1.0, 0.1, {CONTROLLER, '/stray'}, 2, 2) == FOREIGN_PUBLISHER
    # a writer DDS matched that the graph does not list yet could be anyone's
    assert authority.judge(1.0, 0.1, {CONTROLLER}, 1, 2) == GRAPH_UNSETTLED


def test_before_the_first_heartbeat_only_a_single_publishing_node_is_accepted():
    authority, _ = claimed()
    assert authority.judge(0.7, 0.01, {CONTROLLER}, 1, 1) is None
    assert authority.judge(0.7, 0.01, {CONTROLLER, '/stray'}, 2, 2) == FOREIGN_PUBLISHER


def test_silent_heartbeat_ends_the_session_and_later_commands_are_refused():
    authority, session = claimed()
    authority.heartbeat(PumpHeartbeat(session, CONTROLLER), 0.1)
    assert authority.expire(0.55) is None
    end = authority.expire(0.65)
    assert end is not None and end.node == CONTROLLER and 'silent' in end.reason
    assert authority.judge(1.0, 0.7, {CONTROLLER}, 1, 1) == NOT_CLAIMED
    assert authority.sessions_expired == 1


def test_claim_never_heartbeated_expires_and_a_second_claim_waits_for_it():
    authority, _ = claimed()
    session, why = authority.claim(0.2, {CONTROLLER})
    assert session is None and 'claimed by' in why
    assert authority.expire(0.6) is not None
    session, _ = authority.claim(0.7, {CONTROLLER})
    assert session is not None


def test_claim_refused_while_several_nodes_publish_pump_command():
    authority = PumpAuthority(heartbeat_timeout_s=0.5)
    session, why = authority.claim(0.0, {CONTROLLER, '/bag_play'})
    assert session is None and '/bag_play' in why


def test_heartbeat_of_another_session_or_node_is_ignored_and_disarmed_ends():
    authority, session = claimed()
    authority.heartbeat(PumpHeartbeat(session, CONTROLLER), 0.1)
    assert authority.heartbeat(PumpHeartbeat('feedbeef', CONTROLLER), 0.2) is None
    assert authority.heartbeat(PumpHeartbeat(session, '/impostor'), 0.2) is None
    assert authority.heartbeats_ignored == 2
    assert authority.expire(0.65) is not None  # the ignored ones did not keep it alive
    authority, session = claimed()
    end = authority.heartbeat(PumpHeartbeat(session, CONTROLLER, armed=False), 0.1)
    assert end is not None and not authority.live


def test_heartbeat_record_round_trip_and_rejections():
    beat = PumpHeartbeat('ab12', CONTROLLER)
    assert PumpHeartbeat.from_json(beat.to_json()) == beat
    for text in ('', '[1]', '{"session": "", "node": "/a"}', '{"session": "x", "node": "a"}',
                 '{"session": "x", "node": "/a", "armed": 1}', '[' * 100000):
        with pytest.raises(HeartbeatError):
            PumpHeartbeat.from_json(text)
    assert session_from_answer(claim_answer('cafe01')) == 'cafe01'
    assert session_from_answer('granted') is None


# -- the pump thread's driver -------------------------------------------------------------
def test_nonzero_duty_is_leased_and_renewed_each_quarter_lease():
    driver = PumpDriver(lease_ms=400)
    driver.set_target(1.0, 0.0)
    request = driver.next_request(0.0)
    assert request == PumpRequest(1.0, 400)
    driver.on_reply(request, 1.0, 0.01)
    assert driver.next_request(0.05) is None
    assert driver.wait_s(0.05) == pytest.approx(0.06)
    assert driver.next_request(0.11) == PumpRequest(1.0, 400)


def test_off_is_retried_until_the_board_reports_zero():
    driver = PumpDriver(lease_ms=400)
    driver.set_target(1.0, 0.0)
    driver.on_reply(driver.next_request(0.0), 1.0, 0.0)
    driver.set_target(0.0, 1.0)
    off = driver.next_request(1.0)
    assert off == PumpRequest(0.0)
    driver.on_failure(off, 1.3)           # a 5xx or a timeout
    assert driver.next_request(1.31) is None and not driver.off_confirmed
    assert driver.next_request(1.35) == PumpRequest(0.0)
    driver.on_failure(off, 1.4, conflict=True)  # 409: autonomous mode holds the pump
    assert driver.next_request(1.5) is None
    assert driver.next_request(1.6) == PumpRequest(0.0)
    driver.on_board_duty(0.0, autonomous_enabled=False, now_s=1.65)  # a poll saw it off
    assert driver.off_confirmed and driver.next_request(5.0) is None
    assert driver.last_off_latency_s == pytest.approx(0.65)
    assert driver.off_retries == 2


def test_a_board_pump_seen_on_with_nothing_running_it_is_switched_off():
    driver = PumpDriver(lease_ms=400)
    driver.on_board_duty(0.8, autonomous_enabled=True, now_s=0.0)
    assert driver.next_request(0.0) is None  # the firmware's own rule runs it
    driver.on_board_duty(0.8, autonomous_enabled=False, now_s=0.1)
    assert driver.next_request(0.1) == PumpRequest(0.0)


def test_board_of_contract_1_0_gets_no_lease_and_no_renewal():
    driver = PumpDriver(lease_ms=400)
    driver.set_lease_supported(False)
    driver.set_target(0.5, 0.0)
    request = driver.next_request(0.0)
    assert request == PumpRequest(0.5, None)
    driver.on_reply(request, 0.5, 0.0)
    assert driver.next_request(10.0) is None


def test_lost_session_sends_autonomous_off_before_the_pump_off():
    driver = PumpDriver(lease_ms=400)
    driver.disable_autonomous(0.0)
    first = driver.next_request(0.0)
    assert first.autonomous_off
    driver.on_reply(first, None, 0.01)
    assert driver.next_request(0.01) == PumpRequest(0.0)


def test_bad_values_are_refused_with_the_value():
    with pytest.raises(ValueError, match='40'):
        PumpDriver(lease_ms=40)
    with pytest.raises(ValueError, match='nan'):
        PumpDriver(lease_ms=400).set_target(float('nan'), 0.0)
    with pytest.raises(ValueError, match='0'):
        PumpAuthority(heartbeat_timeout_s=0)


def test_an_on_command_refused_409_is_dropped_not_retried():
    driver = PumpDriver(lease_ms=400)
    driver.set_target(0.7, 0.0)
    request = driver.next_request(0.0)
    driver.on_failure(request, 0.01, conflict=True)  # autonomous mode owns the pump
    assert driver.target == 0.0 and driver.next_request(5.0) is None


class _Sink:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def publish_samples(self, *args) -> None: ...

    def publish_state(self, *args) -> None: ...

    def publish_triggered(self, *args) -> None: ...

    def publish_gyro_bias(self, *args) -> None: ...

    def log(self, level: str, text: str) -> None:
        self.lines.append((level, text))


def _info(**extra):
    from sgi_common.firmware.wire import decode_intruder_info
    reply = {'ok': True, 'device': 'sgi-intruder', 'fw': '1.0.3', 'boot_id': '5f3a9c1e',
             't_us': 1000, 'buffer_len': 2048,
             'imu': {'model': 'MPU-6050', 'rate_hz': 500, 'gyro_fs_dps': 500, 'accel_fs_g': 4,
                     'gyro_lsb_per_dps': 65.5, 'accel_lsb_per_g': 8192.0,
                     'gyro_bias_counts': [0, 0, 0]},
             'battery_v': 8.6, 'pump_duty': 0.0,
             'autonomous': {'enabled': False, 'omega_start_dps': 70.0, 'duty': 1.0,
                            'latch': True, 'triggered': None}}
    reply.update(extra)
    return decode_intruder_info(reply)


def test_a_board_of_contract_1_0_is_named_in_a_warning_and_on_diagnostics():
    from sgi_bridge.bridge_config import BridgeConfig
    from sgi_bridge.bridge_worker import BridgeWorker

    sink = _Sink()
    worker = BridgeWorker(BridgeConfig(), sink)
    worker._observe_board_pump(0.0, False, None, _info())
    assert worker.pump.lease_supported is False
    assert [level for level, text in sink.lines if 'contract 1.0' in text] == ['warn']
    snapshot = worker.snapshot()
    assert 'contract 1.0' in snapshot.message and snapshot.level != 'OK'
    assert snapshot.values['pump lease ms'] == 'none (board speaks contract 1.0)'
    # and a 1.1 board is leased without a word
    sink, worker = _Sink(), BridgeWorker(BridgeConfig(), _Sink())
    worker._observe_board_pump(0.0, False, None, _info(fw='1.1.0', pump_lease_ms_left=0))
    assert worker.pump.lease_supported is True
