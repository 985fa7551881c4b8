"""ClockSync and TimestampUnwrapper against synthetic exchanges with a known truth."""

import numpy as np
import pytest
from sgi_bridge.clock_sync import T_US_MODULUS, ClockSync, TimestampUnwrapper

HOST_START_NS = 1_765_000_000_000_000_000  # a 2025-ish epoch time, as time.time_ns() gives


def test_unwrapper_crosses_the_wrap_and_stays_monotonic():
    unwrap = TimestampUnwrapper()
    start = T_US_MODULUS - 3_000_000
    raw = [(start + k * 1000) % T_US_MODULUS for k in range(6000)]
    out = [unwrap.unwrap(t, 'aaaa0001') for t in raw]
    assert out[0] == start
    assert all(b - a == 1000 for a, b in zip(out, out[1:], strict=False))
    assert out[-1] > T_US_MODULUS


def test_unwrapper_older_reading_does_not_move_reference_and_new_boot_resets():
    unwrap = TimestampUnwrapper()
    assert unwrap.unwrap(T_US_MODULUS - 10, 'b1') == T_US_MODULUS - 10
    assert unwrap.unwrap(5, 'b1') == T_US_MODULUS + 5
    # A slightly older reading (a sample fetched after a newer /info) maps below.
    assert unwrap.unwrap(T_US_MODULUS - 20, 'b1') == T_US_MODULUS - 20
    assert unwrap.unwrap(6, 'b1') == T_US_MODULUS + 6
    assert unwrap.unwrap(7, 'b2') == 7  # reboot: micros() restarted


def _simulate(drift_ppm, jitter_ns, asym_ns, seconds=20.0, period_s=0.1, seed=1,
              t_us_start=0):
    """Exchanges with a device clock running (1 + drift_ppm 1e-6) times the host's.

    Each request takes ``base`` one way plus an exponential (bursty) delay; the return leg
    carries ``asym_ns`` extra on average. Returns the sync and a truth function.
    """
    rng = np.random.default_rng(seed)
    rate = 1 + drift_ppm * 1e-6
    offset_us = 123_456_789  # device micros at host start

    def device_us_at(host_ns):
        return offset_us + int((host_ns - HOST_START_NS) * rate / 1000)

    sync = ClockSync()
    unwrap = TimestampUnwrapper()
    t = HOST_START_NS
    for _ in range(int(seconds / period_s)):
        t += int(period_s * 1e9)
        out_leg = 150_000 + rng.exponential(jitter_ns)
        back_leg = 150_000 + asym_ns * rng.random() + rng.exponential(jitter_ns)
        read = t + int(out_leg)
        raw = (device_us_at(read) + t_us_start) % T_US_MODULUS
        sync.add_exchange(t, int(read + back_leg), unwrap.unwrap(raw, 'x'))
    return sync, unwrap, device_us_at, t


@pytest.mark.parametrize('drift_ppm', [50.0, -50.0, 0.0])
def test_fit_tracks_50ppm_drift_with_jitter(drift_ppm):
    sync, unwrap, device_us_at, t_end = _simulate(drift_ppm, jitter_ns=2e6, asym_ns=0)
    est = sync.estimate
    assert est is not None
    assert abs(est.device_drift_ppm - drift_ppm) < 10.0, est
    # Stamp error for samples taken over the last 2 s.
    errors = []
    for k in range(2000):
        host = t_end - 2_000_000_000 + k * 1_000_000
        dev = unwrap.unwrap(device_us_at(host) % T_US_MODULUS, commit=False)
        errors.append(abs(sync.device_us_to_host_ns(dev) - host))
    # 2 ms (mean) exponential jitter per leg: min-RTT selection keeps the error well below it.
    assert np.percentile(errors, 99) < 0.5e6, np.percentile(errors, 99)


def test_asymmetric_delay_bias_is_bounded_by_half_the_asymmetry():
    asym = 1_000_000
    sync, unwrap, device_us_at, t_end = _simulate(20.0, jitter_ns=2e5, asym_ns=asym)
    host = t_end - 1_000_000_000
    dev = unwrap.unwrap(device_us_at(host) % T_US_MODULUS, commit=False)
    # Midpoint estimate: the bias can't exceed half the round-trip asymmetry (+ jitter).
    assert abs(sync.device_us_to_host_ns(dev) - host) < asym / 2 + 0.3e6


def test_fit_across_the_wrap():
    sync, unwrap, device_us_at, t_end = _simulate(
        50.0, jitter_ns=5e5, asym_ns=0, t_us_start=T_US_MODULUS - 123_456_789 - 5_000_000)
    est = sync.estimate
    assert abs(est.device_drift_ppm - 50.0) < 10.0


def test_stamps_strictly_increase_and_nudges_are_counted():
    sync = ClockSync()
    sync.add_exchange(HOST_START_NS, HOST_START_NS + 200_000, 1_000_000)
    first = sync.stamp_ns(1_000_000)
    # The same device time again (e.g. the fit moved): nudged by 1 ns, counted.
    second = sync.stamp_ns(1_000_000)
    assert second == first + 1 and sync.nudged_stamps == 1
    # A later exchange pulls the offset back by 1 ms: stamps still never go backwards.
    sync.add_exchange(HOST_START_NS + 600_000_000 - 1_000_000,
                      HOST_START_NS + 600_000_000 - 1_000_000 + 100_000, 1_600_000)
    third = sync.stamp_ns(1_000_100)
    assert third > second


def test_jittery_reply_in_a_window_does_not_replace_the_clean_one():
    sync = ClockSync(window_s=0.5)
    sync.add_exchange(HOST_START_NS, HOST_START_NS + 100_000, 5_000_000)
    assert not sync.add_exchange(HOST_START_NS + 100_000_000,
                                 HOST_START_NS + 110_000_000, 5_105_000)
    assert sync.estimate.windows == 1
    assert abs(sync.device_us_to_host_ns(5_000_000) - (HOST_START_NS + 50_000)) < 2


def test_rejects_bad_configuration_and_unsynced_use():
    with pytest.raises(ValueError, match='window_s'):
        ClockSync(window_s=float('nan'))
    sync = ClockSync()
    assert sync.estimate is None
    with pytest.raises(RuntimeError, match='no sync point'):
        sync.stamp_ns(1)
    assert not sync.add_exchange(10, 5, 1)


def _loaded_host_exchanges(sync, seconds=30.0, period_s=0.1, seed=2, drift_ppm=50.0):
    """A loaded host: EVERY exchange is delayed 3-30 ms on one leg, four times in five on
    the way back (the bridge's thread waits for a core once the reply is in), so every
    round trip's midpoint is off by >= 1.5 ms, mostly early; the device read is exact."""
    rng = np.random.default_rng(seed)
    rate = 1 + drift_ppm * 1e-6
    t = 5_000_000_000
    for _ in range(int(seconds / period_s)):
        t += int(period_s * 1e9)
        delay = 3e6 + rng.exponential(5e6)
        out_leg, back_leg = (150_000 + delay, 150_000) if rng.random() < 0.2 else (
            150_000, 150_000 + delay)
        read = t + int(out_leg)
        sync.add_exchange(t, int(read + back_leg), int((read - 5_000_000_000) * rate / 1000))
    return lambda host_ns: int((host_ns - 5_000_000_000) * rate / 1000), t


def test_delayed_exchanges_do_not_pull_the_offset():
    # The weighted midpoint average (the fit before the interval intersection) is pulled
    # by the mean asymmetry here: p99 ~2.6 ms; the intersection of the exchanges'
    # intervals is bounded by the prompt leg of each.
    sync = ClockSync(window_s=1.0, max_windows=30)
    device_us_at, t_end = _loaded_host_exchanges(sync)
    errors = [abs(sync.device_us_to_host_ns(device_us_at(h)) - h)
              for h in range(t_end - 2_000_000_000, t_end, 1_000_000)]
    assert np.percentile(errors, 99) < 0.5e6, np.percentile(errors, 99)
    assert sync.estimate.uncertainty_s < 0.5e-3


def test_one_late_exchange_moves_no_stamp():
    sync = ClockSync(window_s=0.5)
    t = 1_000_000_000
    for k in range(40):  # prompt exchanges: 200 us round trips, device = host - 1 s
        host = t + k * 100_000_000
        sync.add_exchange(host, host + 200_000, (host + 100_000) // 1000 - 1_000_000)
    before = sync.device_us_to_host_ns(4_000_000)
    # A reply delayed 40 ms in the next window (its device read was prompt).
    host = t + 40 * 100_000_000
    assert sync.add_exchange(host, host + 40_000_000, (host + 100_000) // 1000 - 1_000_000)
    assert abs(sync.device_us_to_host_ns(4_000_000) - before) < 20_000


def test_host_clock_maps_monotonic_to_ros_once_and_reports_a_wall_step():
    from sgi_bridge.clock_sync import HostClock

    mono = [1_000_000_000]
    step = [0]

    def monotonic_ns():
        mono[0] += 1_000  # every read takes 1 us
        return mono[0]

    def wall_ns():
        return HOST_START_NS + mono[0] + step[0]

    clock = HostClock(monotonic_ns, wall_ns)
    offset = clock.anchor()
    assert abs(offset - HOST_START_NS) <= 1_000
    stamps = [clock.to_ros_ns(1_000_000_000 + k * 2_000_000) for k in range(10)]
    for jump in (1_000_000_000, -1_000_000_000):  # NTP steps +1 s, then back by 1 s
        step[0] = jump
        assert abs(clock.wall_step_ns() - jump) <= 2_000
        assert clock.offset_ns == offset
    stamps += [clock.to_ros_ns(1_000_000_000 + k * 2_000_000) for k in range(10, 20)]
    assert np.all(np.diff(stamps) == 2_000_000)


class _Sink:
    def __init__(self):
        self.stamps: list[tuple[int, int]] = []  # (seq, stamp_ns)
        self.boot_id = None

    def publish_samples(self, samples, stamps_ns, scale, boot_id):
        self.boot_id = boot_id
        self.stamps.extend((s.seq, st) for s, st in zip(samples, stamps_ns, strict=True))

    def publish_state(self, battery_v, pump_duty):
        pass

    def publish_triggered(self, record):
        pass

    def publish_gyro_bias(self, record):
        pass

    def log(self, level, text):
        pass


@pytest.mark.parametrize('jump_s', [1.0, -1.0])
def test_bridge_stamps_keep_their_spacing_across_a_wall_clock_step(jump_s):
    # The worker with a wall clock that steps mid-stream (as NTP does) against the real
    # HTTP emulator: the sync exchanges are timed on the monotonic clock, the stamps keep
    # the offset taken at start. With the wall clock in the fit (before), stamps after a
    # +1 s step moved 1 s and after a -1 s step were nudged 1 ns apart.
    import time

    from fixtures.processes import wait_until
    from sgi_bridge.bridge_config import BridgeConfig
    from sgi_bridge.bridge_worker import BridgeWorker
    from sgi_bridge.clock_sync import HostClock
    from sgi_bridge.emulator import IntruderEmulator, IntruderEmulatorConfig

    # The wall clock is injected whole (the monotonic clock plus the test's step): a step
    # of the machine's own wall clock during the test then changes nothing.
    step = [0]
    wall_at_start = time.time_ns() - time.monotonic_ns()
    clock = HostClock(time.monotonic_ns, lambda: time.monotonic_ns() + wall_at_start + step[0])
    emulator = IntruderEmulator(IntruderEmulatorConfig(rate_hz=500, seed=7, drift_ppm=30.0,
                                                       loop_jitter=True)).start()
    sink = _Sink()
    worker = BridgeWorker(BridgeConfig.from_parameters({'device_url': emulator.url}), sink,
                          host_clock=clock)
    worker.start()
    try:
        assert wait_until(lambda: len(sink.stamps) > 1500, 30)
        step[0] = int(jump_s * 1e9)
        n = len(sink.stamps)
        assert wait_until(lambda: len(sink.stamps) > n + 1500, 30)
        seqs = [s for s, _ in sink.stamps]
        # Both on the monotonic clock (each took its offset to it at its own start).
        stamps = np.array([st for _, st in sink.stamps]) - clock.offset_ns
        truth = np.array([emulator.true_sample_monotonic_ns(s, sink.boot_id) for s in seqs])
    finally:
        worker.stop()
        emulator.stop()
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert np.all(np.diff(stamps) > 0) and worker.clock.nudged_stamps == 0
    # Continuous across the step: every spacing is the true one (the fit settles within
    # the first second; 2 shared cores make a loose bound).
    spacing_error = np.abs(np.diff(stamps) - np.diff(truth))[500:]
    assert spacing_error.max() < 2e6, spacing_error.max()
    error_after = np.abs(stamps - truth)[n:]
    assert np.percentile(error_after, 99) < 2e6
    assert abs(worker.host_clock.wall_step_ns() - jump_s * 1e9) < 5e6
    assert 'stepped' in worker.snapshot().message
