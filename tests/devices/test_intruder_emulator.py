"""The intruder emulator behaves as the firmware contract says: ring and ``dropped``, 409 and
reboots, the ``t_us`` wrap, clock drift, calibration, the autonomous mode, the battery."""

from __future__ import annotations

import math
import threading

from fixtures.processes import wait_until
import numpy as np
import pytest
from sgi_bridge import errors
from sgi_bridge.emulator import read_truth_file
from sgi_bridge.firmware_client import IntruderClient
from sgi_bridge.motion import ScriptedRotation
from sgi_common.firmware.wire import U32_MODULUS

# Generous: the machine is shared and loaded; timeouts are tested on their own.
SLOW_OK_S = 5.0


class ManualClock:
    """A host clock the test moves by hand (ns), shared by the emulator's threads."""

    def __init__(self, start_ns: int = 1_000_000_000_000) -> None:
        self.now_ns = start_ns
        self._lock = threading.Lock()

    def __call__(self) -> int:
        with self._lock:
            return self.now_ns

    def advance(self, seconds: float) -> None:
        with self._lock:
            self.now_ns += round(seconds * 1e9)


def test_ring_overflow_reports_exactly_what_was_lost(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, buffer_len=64)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    after = client.samples(max_samples=1).last_seq
    assert wait_until(lambda: emulator.newest_seq >= after + 64 + 100, timeout=5.0)
    batch = client.samples(after=after, max_samples=1024)
    seqs = [row[0] for row in batch.rows]
    assert batch.dropped > 100
    # The reply starts at the oldest buffered sample; everything before it is counted lost.
    assert seqs[0] == after + 1 + batch.dropped
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert len(seqs) == 64 and batch.last_seq == seqs[-1]
    follow = client.samples(after=batch.last_seq)
    assert follow.dropped == 0
    assert not follow.rows or follow.rows[0][0] == batch.last_seq + 1


def test_paused_samples_force_an_overflow_then_recover(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, buffer_len=128)
    client = IntruderClient(emulator.url, timeout_s=3.0)
    after = client.samples(max_samples=1).last_seq
    emulator.pause_samples(0.4)
    batch = client.samples(after=after, max_samples=1024)  # held ~0.4 s by the board
    assert batch.dropped >= 200 and len(batch.rows) == 128
    assert client.samples(after=batch.last_seq).dropped == 0


def test_newest_without_after_and_nothing_new(intruder_emulator):
    clock = ManualClock()
    emulator = intruder_emulator(rate_hz=100, clock_ns=clock)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    clock.advance(1.0)
    emulator.newest_seq  # noqa: B018 - returns once the second of samples is generated
    batch = client.samples(max_samples=10)
    assert [row[0] for row in batch.rows] == list(range(91, 101))
    same = client.samples(after=batch.last_seq)
    assert same.rows == [] and same.last_seq == batch.last_seq and same.dropped == 0


def test_after_ahead_is_409_and_a_reboot_restarts_seq(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    assert wait_until(lambda: emulator.newest_seq >= 300, timeout=5.0)
    before = client.samples(max_samples=5)
    with pytest.raises(errors.ConflictError) as caught:
        client.samples(after=before.last_seq + 100_000)
    assert caught.value.boot_id == before.boot_id and not caught.value.moving
    client.calibrate(32)
    old_boot = emulator.boot_id
    new_boot = emulator.reboot()
    assert new_boot != old_boot
    with pytest.raises(errors.ConflictError) as caught:
        client.samples(after=before.last_seq)
    assert caught.value.boot_id == new_boot
    fresh = client.samples(after=0, max_samples=1024)
    assert fresh.boot_id == new_boot and fresh.rows[0][0] == 1
    info = client.info()
    assert info.imu.gyro_bias_counts == (0, 0, 0) and info.pump_duty == 0.0
    assert emulator.true_sample_time_ns(0, old_boot) < emulator.true_sample_time_ns(0)


def test_scheduled_reboot_fault(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, reboot_at_s=0.2)
    first = emulator.boot_id
    assert wait_until(lambda: emulator.boot_id != first, timeout=5.0)
    assert IntruderClient(emulator.url, timeout_s=SLOW_OK_S).info().boot_id == emulator.boot_id


def test_t_us_wraps_at_2_pow_32(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, t_us_start=U32_MODULUS - 150_000)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    assert wait_until(lambda: emulator.newest_seq >= 400, timeout=5.0)
    rows = client.samples(after=0, max_samples=400).rows
    t_us = [row[1] for row in rows]
    steps = {(b - a) % U32_MODULUS for a, b in zip(t_us, t_us[1:], strict=False)}
    assert steps == {1000}
    assert any(b < a for a, b in zip(t_us, t_us[1:], strict=False)), 'no wrap seen'
    assert all(0 <= t < U32_MODULUS for t in t_us)


def test_loop_jitter_spaces_samples_as_contract_1_1_says(intruder_emulator):
    # A host clock moved by hand: 20 s of samples at once, the same draws at every run.
    clock = ManualClock()
    emulator = intruder_emulator(rate_hz=500, seed=3, loop_jitter=True, drift_ppm=30.0,
                                 buffer_len=16384, clock_ns=clock)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    clock.advance(20.0)
    newest = emulator.newest_seq
    rows = []
    while not rows or rows[-1][0] < newest:
        rows += client.samples(after=rows[-1][0] if rows else 0, max_samples=1024).rows
    seqs = [r[0] for r in rows]
    assert seqs == list(range(1, newest + 1))  # every seq exists
    spacing = np.diff([r[1] for r in rows])
    assert spacing.min() > 0
    assert np.mean(np.abs(spacing - 2000) <= 500) > 0.9  # most within 0.5 ms of 2 ms
    assert 0.003 < np.mean(spacing > 4000) < 0.03  # about one in a hundred beyond 4 ms
    assert spacing.max() <= 22_000 and np.mean(spacing < 1000) > 0.005  # late, then quick
    # The truth is the read time: t_us and the host time of each sample agree.
    truth = np.array([emulator.true_sample_time_ns(s) for s in seqs])
    assert np.allclose(np.diff(truth), spacing * 1e3 / (1 + 30e-6), atol=2)
    assert [emulator.sample_t_us(s) for s in seqs[:50]] == [r[1] for r in rows[:50]]
    # Seeded: the same seed reads at the same times.
    again = intruder_emulator(rate_hz=500, seed=3, loop_jitter=True, clock_ns=ManualClock())
    assert [again.sample_t_us(s) for s in range(1, 500)] == [r[1] for r in rows[:499]]


@pytest.mark.parametrize('drift_ppm', [50.0, -50.0])
def test_drift_makes_the_device_clock_run_fast_or_slow(intruder_emulator, drift_ppm):
    clock = ManualClock()
    emulator = intruder_emulator(rate_hz=1000, drift_ppm=drift_ppm, clock_ns=clock)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    start = client.info()
    clock.advance(20.0)  # 20 s of host time: 50 ppm is 1000 us
    emulator.newest_seq  # noqa: B018 - returns once the 20 s of samples are generated
    end = client.info()
    elapsed_us = (end.t_us - start.t_us) % U32_MODULUS
    assert elapsed_us == pytest.approx(20e6 * (1 + drift_ppm * 1e-6), abs=1)
    newest = client.samples(max_samples=1).last_seq
    assert newest == pytest.approx(20e3 * (1 + drift_ppm * 1e-6), abs=1)
    # Ground truth: sample times are exact device periods seen through the drifting clock.
    span_ns = emulator.true_sample_time_ns(newest) - emulator.true_sample_time_ns(0)
    assert span_ns == pytest.approx(newest * 1e6 / (1 + drift_ppm * 1e-6), abs=2)


def test_truth_times_are_causal_and_written_to_the_file(intruder_emulator, tmp_path):
    truth_path = tmp_path / 'truth.csv'
    emulator = intruder_emulator(rate_hz=1000, truth_file=str(truth_path))
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    assert wait_until(lambda: emulator.newest_seq >= 100, timeout=5.0)
    batch = client.samples(after=0, max_samples=100)
    exchange = client.last_exchange
    for row in batch.rows:
        # A sample cannot be in a reply before it was taken.
        assert emulator.true_sample_monotonic_ns(row[0]) <= exchange.t_recv_ns
    assert wait_until(lambda: len(read_truth_file(truth_path)) >= 101, timeout=5.0)
    truth = read_truth_file(truth_path)
    for row in batch.rows:
        assert truth[(batch.boot_id, row[0])] == emulator.true_sample_time_ns(row[0])
    monotonic = read_truth_file(truth_path, clock='monotonic')
    for row in batch.rows:
        assert monotonic[(batch.boot_id, row[0])] == emulator.true_sample_monotonic_ns(row[0])
    assert truth_path.read_text().splitlines()[0] == 'boot_id,seq,host_time_ns,monotonic_ns'


def test_calibration_removes_the_sensor_bias(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, gyro_bias_dps=(0.6, -0.4, 0.25), seed=7)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    bias = client.calibrate(512)
    expected = np.array([0.6, -0.4, 0.25]) * 65.5
    assert np.abs(np.array(bias) - expected).max() <= 2.0
    assert client.info().imu.gyro_bias_counts == bias
    after = client.samples(max_samples=1).last_seq
    assert wait_until(lambda: emulator.newest_seq >= after + 500, timeout=5.0)
    rows = np.array(client.samples(after=after, max_samples=500).rows)
    gyro_mean = rows[:, 5:8].mean(axis=0)
    # Residual = estimate error (SE 7.3 / sqrt(512) = 0.32 counts) + rounding (<= 0.5) + this
    # mean's own noise (SE 0.33): 2.5 counts is beyond 3 sigma; the bias itself was 39 counts.
    assert np.abs(gyro_mean).max() < 2.5, gyro_mean


def test_calibration_while_rotating_is_409_moving_and_keeps_the_bias(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, motion=ScriptedRotation())
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    emulator.release_now()
    with pytest.raises(errors.ConflictError) as caught:
        client.calibrate(128)
    assert caught.value.moving and caught.value.path == '/api/v1/calibrate'
    assert client.info().imu.gyro_bias_counts == (0, 0, 0)


def _first_seq_above(emulator, profile: ScriptedRotation, threshold_dps: float) -> int:
    """Scan the scripted profile at the emulator's sample times (noise-free, bias-free)."""
    lsb = emulator.mpu.gyro_lsb_per_dps
    seq = 0
    while True:
        t_s = (emulator.true_sample_time_ns(seq) - emulator.release_host_ns) / 1e9
        if t_s >= 0:
            counts = round(math.degrees(profile.omega_theta(t_s)[0]) * lsb)
            if abs(counts) / lsb >= threshold_dps:
                return seq
        seq += 1


@pytest.mark.parametrize('latch', [True, False])
def test_autonomous_trigger_at_the_first_sample_over_threshold(intruder_emulator,
                                                              release_emulator, latch):
    release = release_emulator()
    profile = ScriptedRotation()
    emulator = intruder_emulator(rate_hz=1000, motion=profile, release_signal=release,
                                 noise=False, gyro_bias_dps=(0.0, 0.0, 0.0))
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    client.set_autonomous(True, omega_start_dps=70.0, duty=0.8, latch=latch)
    with pytest.raises(errors.ConflictError) as caught:
        client.set_pump(0.5)
    assert 'autonomous' in str(caught.value)
    release.release_now()
    assert wait_until(lambda: client.info().autonomous.triggered is not None, timeout=5.0)
    triggered = client.info().autonomous.triggered
    expected = _first_seq_above(emulator, profile, 70.0)
    assert triggered.seq == expected
    assert triggered.t_us == emulator.sample_t_us(expected)
    t0_s = (emulator.true_sample_time_ns(expected) - emulator.release_host_ns) / 1e9
    assert t0_s == pytest.approx(profile.first_time_above(70.0), abs=0.002)
    rows = {row[0]: row for row in client.samples(after=expected - 2, max_samples=3).rows}
    assert abs(rows[expected][7]) / 65.5 >= 70.0 > abs(rows[expected - 1][7]) / 65.5
    # After the profile ends (T = 0.6 s) the pump is still on only with latch.
    assert wait_until(lambda: emulator.newest_seq > expected + 600, timeout=5.0)
    info = client.info()
    assert info.pump_duty == (0.8 if latch else 0.0)
    assert info.autonomous.triggered == triggered  # kept until disarmed
    client.set_autonomous(False)
    info = client.info()
    assert info.autonomous.triggered is None and info.pump_duty == 0.0
    assert client.set_pump(0.3).pump_duty == 0.3


def test_reactive_motion_rotates_less_with_the_pump(intruder_emulator):
    def total_rotation_deg(autonomous: bool, pump_before_release: bool = False) -> float:
        profile = ScriptedRotation(reactive=True)
        emulator = intruder_emulator(rate_hz=500, motion=profile, noise=False,
                                     gyro_bias_dps=(0.0, 0.0, 0.0))
        client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
        if autonomous:
            client.set_autonomous(True, omega_start_dps=70.0)
        if pump_before_release:  # the paper's "ON" condition: pumping from the arm
            client.set_pump(1.0)
        after = client.samples(max_samples=1).last_seq
        emulator.release_now()
        assert wait_until(lambda: emulator.newest_seq > after + 400, timeout=5.0)
        rows = np.array(client.samples(after=after, max_samples=400).rows)
        return float(rows[:, 7].sum() / 65.5 / 500.0)

    passive = total_rotation_deg(False)
    active = total_rotation_deg(True)
    assert passive == pytest.approx(40.0, abs=1.0)
    assert active < 0.5 * passive
    assert total_rotation_deg(False, pump_before_release=True) < 0.5 * passive


def test_battery_cutoff_forces_the_pump_off(intruder_emulator):
    emulator = intruder_emulator(battery_start_v=6.7, battery_pump_drain_v_per_s=1.0)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    assert client.set_pump(1.0).pump_duty == 1.0
    assert wait_until(lambda: client.info().pump_duty == 0.0, timeout=5.0)
    info = client.info()
    assert info.battery_v < 6.5
    with pytest.raises(errors.ConflictError) as caught:
        client.set_pump(0.5)
    assert 'battery' in str(caught.value)
    assert client.set_pump(0.0).pump_duty == 0.0


def test_battery_discharges_slowly_when_idle(intruder_emulator):
    clock = ManualClock()
    emulator = intruder_emulator(rate_hz=100, clock_ns=clock, battery_start_v=8.6)
    clock.advance(100.0)
    assert emulator.battery_v == pytest.approx(8.6 - 100 * 0.0002, abs=1e-6)
    emulator.set_battery_v(8.0)
    assert IntruderClient(emulator.url, timeout_s=SLOW_OK_S).info().battery_v == 8.0


class BlockingMotion:
    """At rest until released; after the release, sample() blocks until ``go`` is set (a
    simulated plant that lags behind real time)."""

    def __init__(self) -> None:
        self.go = threading.Event()
        self.blocked = threading.Event()

    def sample(self, t_s):
        if t_s is not None and t_s >= 0.0 and not self.go.is_set():
            self.blocked.set()
            self.go.wait(30.0)
        return (0.0, 0.0, 0.0), (0.0, 9.80665, 0.0)

    def on_release(self, t_host_s: float) -> None:
        return None

    def on_pump(self, duty: float, t_s) -> None:
        return None


def test_a_blocking_motion_source_does_not_block_the_routes(intruder_emulator):
    motion = BlockingMotion()
    emulator = intruder_emulator(rate_hz=1000, motion=motion)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    before = client.samples(max_samples=1).last_seq
    emulator.release_now()
    try:
        assert motion.blocked.wait(SLOW_OK_S)
        # The generator is stuck in the motion source: the board still answers, with the
        # samples that exist, and takes commands.
        info = client.info()
        stuck = client.samples(after=before, max_samples=1024)
        assert client.set_pump(0.4).pump_duty == 0.4
        assert info.boot_id == stuck.boot_id
    finally:
        motion.go.set()
    # Once the plant catches up, the late samples arrive, contiguous, with their true times.
    assert wait_until(lambda: emulator.newest_seq > stuck.last_seq + 100, timeout=5.0)
    late = client.samples(after=stuck.last_seq, max_samples=100)
    assert late.dropped == 0
    assert [row[0] for row in late.rows] == list(range(stuck.last_seq + 1,
                                                       stuck.last_seq + 101))
    assert emulator.server.counters['requests'] >= 5


def test_magnet_opened_over_http_starts_the_motion_in_process(intruder_emulator,
                                                              release_emulator):
    from sgi_bridge.firmware_client import ReleaseClient

    release = release_emulator()
    emulator = intruder_emulator(rate_hz=500, motion=ScriptedRotation(), release_signal=release)
    assert emulator.release_host_ns is None
    ReleaseClient(release.url, timeout_s=SLOW_OK_S).set_magnet(False)
    assert emulator.release_host_ns == release.release_times_ns[-1]
    ReleaseClient(release.url, timeout_s=SLOW_OK_S).set_magnet(True)  # the next intruder hangs
    assert emulator.release_host_ns is None


class RecordingMotion:
    """At rest; records every duty the emulator tells it (the plant's view of the pump)."""

    def __init__(self) -> None:
        self.duties: list[float] = []

    def sample(self, t_s):
        return (0.0, 0.0, 0.0), (0.0, 9.80665, 0.0)

    def on_release(self, t_host_s: float) -> None:
        return None

    def on_pump(self, duty: float, t_s) -> None:
        self.duties.append(duty)


def test_contract_1_1_pump_lease_and_inflation_limit_over_http(intruder_emulator):
    import requests

    clock = ManualClock()
    motion = RecordingMotion()
    emulator = intruder_emulator(rate_hz=100, clock_ns=clock, motion=motion)
    session = requests.Session()
    session.trust_env = False

    def call(method: str, name: str, body: dict | None = None) -> tuple[int, dict]:
        reply = session.request(method, f'{emulator.url}/api/v1/{name}', json=body,
                                timeout=SLOW_OK_S)
        return reply.status_code, reply.json()

    status, info = call('GET', 'info')
    assert info['fw'].startswith('1.1.') and info['pump_lease_ms_left'] == 0
    assert call('POST', 'pump', {'duty': 0.7, 'lease_ms': 49})[0] == 400
    status, pump = call('POST', 'pump', {'duty': 0.7, 'lease_ms': 200})
    assert status == 200 and pump['pump_duty'] == 0.7 and pump['lease_ms_left'] == 200
    clock.advance(0.15)
    assert call('GET', 'info')[1]['pump_lease_ms_left'] == 50
    status, pump = call('POST', 'pump', {'duty': 0.7, 'lease_ms': 200})  # renewed at 150 ms
    assert pump['t_us'] == 150_000 and pump['lease_ms_left'] == 200
    clock.advance(0.25)
    status, info = call('GET', 'info')
    assert info['pump_duty'] == 0.0 and info['pump_lease_expired_t_us'] == 350_000
    assert call('GET', 'samples')[1]['pump_lease_expired_t_us'] == 350_000
    assert motion.duties == [0.7, 0.0]  # the plant heard the firmware switch it off
    assert emulator.counters['pump_lease_expiries'] == 1
    assert 'pump_lease_expired_t_us' not in call('POST', 'pump', {'duty': 0.0})[1]
    assert 'pump_lease_expired_t_us' not in call('GET', 'info')[1]
    status, error = call('POST', 'autonomous', {'enabled': True, 'max_on_ms': 5})
    assert status == 400 and 'max_on_ms' in error['error']
    status, armed = call('POST', 'autonomous', {'enabled': True, 'max_on_ms': 100})
    assert status == 200 and armed['autonomous']['max_on_ms'] == 100
    auto = call('GET', 'info')[1]['autonomous']
    assert auto['max_on_ms'] == 100 and auto['max_on_expired'] is False
