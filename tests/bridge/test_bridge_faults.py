"""bridge_node (a process) against a misbehaving intruder emulator over real HTTP.

Every case: the fault goes on, the bridge reports it (diagnostics + exactly one log line),
nothing invalid is published, no stamp goes backwards, the loss is counted, and after the
fault goes off the bridge publishes again. The cases share one bridge process and run in
file order (the wrap case first: the emulator starts 5 s before its t_us wraps).
"""

from __future__ import annotations

import json
import re

from _bridge_rig import TOKEN, BridgeRig, check_stream
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest

pytestmark = pytest.mark.ros

FAILING = r'intruder link failing'
RECOVERED = r'intruder link recovered'


def test_t_us_wrap_is_continuous(bridge_rig: BridgeRig):
    rig = bridge_rig
    start = len(rig.recorder.imu)
    # Wait until the board's 32-bit micros() wrapped, then one more second of samples.
    assert wait_until(lambda: rig.emulator.device_t_us() < 2**31, 15)
    assert rig.wait_new_samples(500) and rig.wait_caught_up()
    seen = check_stream(rig, start)
    assert seen['missing'] == 0 and seen['boots'] == 1
    assert rig.diag_int('rejected total') == 0
    assert not rig.log_lines(r'rejected')


def _link_case(rig: BridgeRig, switch_on, switch_off, error_kind: str) -> None:
    """A transport fault: link goes down (one line), comes back (one line), losses counted.

    ``error_kind``: a regex the error must match.
    """
    failing_before = len(rig.log_lines(FAILING))
    recovered_before = len(rig.log_lines(RECOVERED))
    lost_before = rig.diag_int('dropped by ring') + rig.diag_int('lost on link')
    start = len(rig.recorder.imu)
    switch_on()
    try:
        assert wait_until(lambda: rig.diag().get('link state') == 'down'
                          and re.search(error_kind, rig.diag().get('last error', '')), 10), (
            rig.diag())
        assert rig.diag_level() == 2  # ERROR
        # Let it fail for a while (many requests): repeats must stay out of the log.
        counters = rig.emulator.server.counters
        n_requests = counters.get('requests', 0)
        assert wait_until(lambda: counters.get('requests', 0) >= n_requests + 3, 10), (
            rig.bridge.output()[-3000:])
    finally:
        switch_off()
    assert wait_until(lambda: len(rig.log_lines(RECOVERED)) > recovered_before, 10), rig.diag()
    # Counted at recovery: on a loaded machine a later, unrelated stall may start another
    # episode (and its own single line).
    failing = rig.log_lines(FAILING)[failing_before:]
    assert len(failing) == 1 and re.search(error_kind, failing[0]), failing
    assert len(rig.log_lines(RECOVERED)) == recovered_before + 1
    assert rig.wait_caught_up()
    seen = check_stream(rig, start)
    # The bridge catches up from the ring; whatever the ring overwrote meanwhile (outages
    # of more than 4 s at 500 Hz) is exactly what it reports lost.
    assert wait_until(lambda: rig.diag_int('dropped by ring') + rig.diag_int('lost on link')
                      - lost_before == seen['missing'], 5), (seen, rig.diag())


def test_malformed_json(bridge_rig: BridgeRig):
    faults = bridge_rig.emulator.faults
    _link_case(bridge_rig, lambda: faults.update(malformed_json_probability=1.0),
               faults.clear, 'MalformedReplyError')


def test_truncated_body(bridge_rig: BridgeRig):
    faults = bridge_rig.emulator.faults
    _link_case(bridge_rig, lambda: faults.update(truncated_body_probability=1.0),
               faults.clear, 'Error')


def test_body_of_megabytes(bridge_rig: BridgeRig):
    faults = bridge_rig.emulator.faults
    # Refused at the size limit, or (loaded host) at the client's whole-reply deadline.
    _link_case(bridge_rig, lambda: faults.update(oversized_body_probability=1.0,
                                                 oversized_body_bytes=6_000_000),
               faults.clear, 'MalformedReplyError|DeviceTimeoutError')


def test_5xx(bridge_rig: BridgeRig):
    faults = bridge_rig.emulator.faults
    _link_case(bridge_rig, lambda: faults.update(error_probability=1.0), faults.clear,
               'Error')


def test_timeouts(bridge_rig: BridgeRig):
    faults = bridge_rig.emulator.faults
    _link_case(bridge_rig, lambda: faults.update(latency_ms=2500.0), faults.clear,
               'DeviceTimeoutError')


def test_connection_dropped_without_reply(bridge_rig: BridgeRig):
    faults = bridge_rig.emulator.faults
    _link_case(bridge_rig, lambda: faults.update(drop_probability=1.0), faults.clear,
               'ConnectionFailedError')


def test_401_wrong_token(bridge_rig: BridgeRig):
    server = bridge_rig.emulator.server

    def wrong() -> None:
        server.token = 'another-token'

    def right() -> None:
        server.token = TOKEN

    _link_case(bridge_rig, wrong, right, 'UnauthorizedError')


@pytest.mark.parametrize('knob, reason', [
    ('wrong_type_probability', 'not_integer'),
    ('nan_probability', 'not_integer'),
    ('missing_column_probability', 'malformed_row'),
    ('out_of_range_probability', 'out_of_range'),
    ('duplicate_probability', 'duplicate_seq'),
    ('out_of_order_probability', 'out_of_order_seq'),
])
def test_bad_rows(bridge_rig: BridgeRig, knob: str, reason: str):
    rig = bridge_rig
    key = f'rejected {reason}'
    before = rig.diag_int(key)
    rejected_before = rig.diag_int('rejected total')
    lost_before = rig.diag_int('lost on link')
    start = len(rig.recorder.imu)
    rig.emulator.row_faults.update(**{knob: 0.05})
    try:
        assert wait_until(lambda: rig.diag_int(key) >= before + 10, 10), rig.diag()
        assert rig.diag_level() >= 1  # WARN while rows are being rejected
    finally:
        rig.emulator.row_faults.clear()
    assert rig.wait_caught_up()
    seen = check_stream(rig, start)
    # Every sample not published is one the bridge counted as rejected (not as lost).
    assert wait_until(lambda: seen['missing'] <= rig.diag_int('rejected total')
                      - rejected_before, 5), (seen, rig.diag())
    assert rig.diag_int('lost on link') == lost_before
    if reason == 'duplicate_seq':
        assert seen['missing'] == 0
    # One log line per kind of rejection for the whole run (repeats throttled).
    lines = rig.log_lines(rf'rejected \d+ sample row\(s\) from the board \({reason}\)')
    assert len(lines) == 1, lines
    assert wait_until(rig.diag_clear, 5), rig.diag()


def test_ring_overflow_counts_dropped(bridge_rig: BridgeRig):
    rig = bridge_rig
    dropped_before = rig.diag_int('dropped by ring')
    lost_before = rig.diag_int('lost on link')
    start = len(rig.recorder.imu)
    # /samples held for 6 s at 500 Hz: 3000 samples > the ring's 2048.
    rig.emulator.pause_samples(6.0)
    assert wait_until(lambda: rig.diag_int('dropped by ring') > dropped_before, 15), rig.diag()
    assert rig.wait_caught_up()
    seen = check_stream(rig, start)
    dropped = rig.diag_int('dropped by ring') - dropped_before
    assert seen['missing'] == dropped > 0, seen
    assert rig.diag_int('lost on link') == lost_before


def test_reboot(bridge_rig: BridgeRig):
    rig = bridge_rig
    reboots_before = len(rig.log_lines(r'rebooted'))
    start = len(rig.recorder.imu)
    old_boot = rig.emulator.boot_id
    new_boot = rig.emulator.reboot()
    assert wait_until(lambda: rig.diag().get('boot_id') == new_boot, 10), rig.diag()
    assert rig.wait_caught_up()
    seen = check_stream(rig, start)  # stamps keep increasing across the reboot
    assert seen['boots'] == 2
    boots = {k[0] for k in rig.seqs(max(start - 1, 0)) if k is not None}
    assert boots == {old_boot, new_boot}
    assert len(rig.log_lines(r'rebooted')) == reboots_before + 1


def test_calibrate_service_and_latched_bias(bridge_rig: BridgeRig):
    from std_srvs.srv import Trigger

    rig = bridge_rig
    client = rig.spinning.node.create_client(Trigger, 'calibrate_gyro')
    assert client.wait_for_service(timeout_sec=scaled(10))
    response = client.call_async(Trigger.Request())
    assert wait_until(response.done, 15)
    result = response.result()
    assert result.success, result.message
    bias = list(rig.emulator.gyro_bias_counts)
    assert str(bias) in result.message
    assert wait_until(lambda: rig.strings.get('gyro_bias'), 5)
    record = json.loads(rig.strings['gyro_bias'][-1])
    assert record['bias_counts'] == bias and record['boot_id'] == rig.emulator.boot_id


def test_pump_command_and_409_in_autonomous_mode(bridge_rig: BridgeRig):
    from std_msgs.msg import Float32
    from std_srvs.srv import SetBool

    rig = bridge_rig
    node = rig.spinning.node
    pub = node.create_publisher(Float32, 'pump/command', 10)
    assert wait_until(lambda: pub.get_subscription_count() > 0, 10)
    # Only the claimant switches the pump on (decision 008): this node plays the controller.
    claimant = PumpClaimant(node)
    pub.publish(Float32(data=0.5))
    assert wait_until(lambda: rig.emulator.pump_duty == 0.5, 5)
    assert wait_until(lambda: 0.5 in rig.pump_duty, 5)
    pub.publish(Float32(data=0.0))
    assert wait_until(lambda: rig.emulator.pump_duty == 0.0, 5)

    enable = node.create_client(SetBool, 'autonomous/enable')
    assert enable.wait_for_service(timeout_sec=scaled(10))
    future = enable.call_async(SetBool.Request(data=True))
    assert wait_until(future.done, 10) and future.result().success, future.result()
    try:
        for _ in range(3):
            pub.publish(Float32(data=0.7))
        # The pump thread sends the newest duty: three quick commands may be one request.
        assert wait_until(lambda: rig.diag_int('pump commands refused (autonomous)') >= 1, 10)
        # The count is raised before the line is logged: wait for the line too.
        assert wait_until(lambda: rig.log_lines(r'refused \(409\)'), 5), rig.diag()
        lines = rig.log_lines(r'refused \(409\)')
        assert len(lines) == 1, lines
        assert rig.emulator.pump_duty == 0.0
        # The firmware triggers on its own: release the intruder (scripted rotation).
        rig.emulator.release_now()
        assert wait_until(lambda: rig.strings.get('autonomous/triggered'), 10)
        record = json.loads(rig.strings['autonomous/triggered'][-1])
        seq, t_us = rig.emulator.triggered
        assert (record['seq'], record['t_us'], record['boot_id']) == (
            seq, t_us, rig.emulator.boot_id)
        # On the monotonic clock (the bridge's and the emulator's offsets to it differ by
        # any step of the wall clock between their starts).
        true_ns = rig.emulator.true_sample_monotonic_ns(seq)
        error_ns = record['stamp_ns'] - rig.stamp_offset_ns() - true_ns
        assert abs(error_ns) < 20e6, error_ns
        assert wait_until(lambda: rig.emulator.pump_duty == 1.0, 5)
    finally:
        future = enable.call_async(SetBool.Request(data=False))
        assert wait_until(future.done, 10) and future.result().success
        claimant.release()
        rig.emulator.rehang()


class PumpClaimant:
    """The test node as the controller of decision 008: claims pump/claim, heartbeats."""

    def __init__(self, node) -> None:
        from sgi_common.control.pump_claim import PumpHeartbeat, session_from_answer
        from std_msgs.msg import String
        from std_srvs.srv import SetBool

        self._node = node
        self._client = node.create_client(SetBool, 'pump/claim')
        assert self._client.wait_for_service(timeout_sec=scaled(10))
        future = self._client.call_async(SetBool.Request(data=True))
        assert wait_until(future.done, 10) and future.result().success, future.result()
        session = session_from_answer(future.result().message)
        beat = String(data=PumpHeartbeat(session, node.get_fully_qualified_name()).to_json())
        pub = node.create_publisher(String, 'controller/heartbeat', 10)
        pub.publish(beat)
        self._timer = node.create_timer(0.1, lambda: pub.publish(beat))

    def release(self) -> None:
        from std_srvs.srv import SetBool

        self._node.destroy_timer(self._timer)
        future = self._client.call_async(SetBool.Request(data=False))
        assert wait_until(future.done, 10) and future.result().success


def test_parameters_rejected_at_run_time_with_reasons(bridge_rig: BridgeRig):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    node = bridge_rig.spinning.node
    client = node.create_client(SetParameters, '/bridge_node/set_parameters')
    assert client.wait_for_service(timeout_sec=scaled(10))

    def set_param(name: str, value: ParameterValue):
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name=name, value=value)]))
        assert wait_until(future.done, 10)
        return future.result().results[0]

    def double(v: float) -> ParameterValue:
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)

    nan = set_param('poll_period_s', double(float('nan')))
    # rclpy's descriptor range check or our callback: either way refused, with the value.
    assert not nan.successful and 'nan' in nan.reason.lower()
    negative = set_param('poll_period_s', double(-0.01))
    assert not negative.successful and '-0.01' in negative.reason
    url = set_param('device_url', ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                 string_value='ftp://x'))
    assert not url.successful and url.reason
    ok = set_param('autonomous.omega_start_dps', double(60.0))
    assert ok.successful, ok.reason


def test_refused_connection_then_device_back(bridge_rig: BridgeRig):
    from dataclasses import replace

    from sgi_bridge.emulator import IntruderEmulator

    rig = bridge_rig
    old = rig.emulator
    port = old.port
    failing_before = len(rig.log_lines(FAILING))
    start = len(rig.recorder.imu)
    old.stop()
    assert wait_until(lambda: 'ConnectionFailedError' in rig.diag().get('last error', ''), 10)
    # The board comes back on the same address (a power cycle: new boot_id; another seed,
    # or the new emulator would draw the first boot_id of this run again).
    rig.emulator = IntruderEmulator(replace(old.config, port=port, seed=12),
                                    motion=old.motion).start()
    assert wait_until(lambda: rig.diag().get('boot_id') == rig.emulator.boot_id
                      and rig.diag().get('link state') == 'up', 10), rig.diag()
    assert rig.wait_caught_up()
    check_stream(rig, start)
    assert len(rig.log_lines(FAILING)) == failing_before + 1


def test_token_never_in_output_or_messages_and_clean_exit(bridge_rig: BridgeRig):
    rig = bridge_rig
    code = rig.bridge.stop()
    out = rig.bridge.output()
    assert code == 0, out[-3000:]
    assert TOKEN not in out
    assert 'Traceback' not in out, out[-3000:]
    for texts in rig.strings.values():
        assert all(TOKEN not in t for t in texts)
    for _, message, values in rig.diagnostics:
        assert TOKEN not in message and all(TOKEN not in v for v in values.values())
    assert all(TOKEN.encode() not in raw for raw in rig.recorder.raw)
