"""The published stream against the emulator's ground truth, start-up parameter checks.

Bridge and emulator run as separate processes (as in the lab); the test process only
subscribes. Bounds are loose on purpose (2 shared cores): the benchmark measures.
"""

from __future__ import annotations

from pathlib import Path

from fixtures.devices import write_token_file
from fixtures.processes import wait_until
import pytest
import yaml

TOKEN = 'stream-test-token-5c1d'
CONFIG = Path(__file__).resolve().parents[2] / 'ros_ws/src/sgi_bridge/config/bridge_node.yaml'


@pytest.mark.ros
@pytest.mark.parametrize('rate_hz', [1000, 500])
def test_stream_complete_monotonic_and_close_to_truth(rate_hz, launcher, emulator_process,
                                                      ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from fixtures.lab_graph import TopicLog, diagnostic_value
    from sgi_bridge.ros_conv import ImuStreamRecorder
    from sgi_bridge.stream_check import STAMP_OFFSET_KEY, analyze_stream, read_truth_file

    truth_path = tmp_path / 'truth.csv'
    token_file = str(write_token_file(tmp_path, TOKEN))
    emulator, url = emulator_process.start_intruder(
        '--rate-hz', str(rate_hz), '--drift-ppm', '50', '--jitter-ms', '2', '--loop-jitter',
        '--seed', '3',
        '--token-file', token_file, '--truth-file', str(truth_path))
    recorder = ImuStreamRecorder(ros_node.node)
    diagnostics = TopicLog(ros_node, DiagnosticArray, '/diagnostics', 50)
    bridge = launcher.ros_run('sgi_bridge', 'bridge_node',
                              params={'device_url': url, 'token_file': token_file})
    # Settle: the first second includes the initial backlog and the first sync points.
    assert wait_until(lambda: len(recorder.imu) > rate_hz, 30), bridge.output()[-3000:]
    start = len(recorder.imu)
    n = 4 * rate_hz
    assert wait_until(lambda: len(recorder.imu) >= start + n, 30)
    imu = recorder.imu[start:start + n]
    assert wait_until(lambda: all(s in recorder.refs for _, s in imu), 5)
    refs = dict(recorder.refs)
    last_seq = max(refs[s][1] for _, s in imu)
    boot_id = refs[imu[0][1]][0]
    assert wait_until(lambda: (boot_id, last_seq) in read_truth_file(truth_path), 5)
    # Compared on the monotonic clock the three processes share: a step of the machine's
    # wall clock between the emulator's and the bridge's starts moves neither side.
    assert wait_until(lambda: diagnostic_value(diagnostics, 'sgi_bridge: intruder link',
                                               STAMP_OFFSET_KEY) is not None, 10)
    stamp_offset_ns = int(diagnostic_value(diagnostics, 'sgi_bridge: intruder link',
                                           STAMP_OFFSET_KEY))
    stats = analyze_stream(imu, refs, read_truth_file(truth_path, clock='monotonic'),
                           stamp_offset_ns)

    # A jittered board (contract 1.1 timing): every sample is valid and published.
    assert stats.published_fraction >= 0.999, stats.summary()
    assert stats.duplicates == 0 and stats.stamps_not_increasing == 0, stats.summary()
    assert stats.unmatched == 0, stats.summary()
    # Loose for 2 shared cores (the benchmark measures: p99 < 1 ms). Under load the old
    # midpoint fit followed the one-sided delays of the sync replies (p99 17 ms on CI with
    # 360 ms latency); the interval intersection is bounded by the prompt legs.
    assert stats.stamp_error_ms[1] < 3.0, stats.summary()

    assert bridge.stop() == 0
    assert emulator.stop() == 0
    assert TOKEN not in bridge.output()
    assert all(TOKEN not in source for source, _ in refs.values())


@pytest.mark.ros
@pytest.mark.parametrize('name, value, reason', [
    ('device_url', 'ftp://127.0.0.1:8080', 'scheme must be http'),
    ('device_url', 'http://user:pw@127.0.0.1:8080', 'user info'),
    ('poll_period_s', '.nan', 'nan'),
    ('poll_period_s', 'fast', 'type'),
    ('poll_period_s', '-0.5', '-0.5'),
    ('max_samples_per_request', '5000', '5000'),
])
def test_bad_parameters_refused_at_start_with_reason(name, value, reason, launcher):
    bridge = launcher.ros_run('sgi_bridge', 'bridge_node', params={name: value})
    assert wait_until(lambda: bridge.popen.poll() is not None, 20), bridge.output()
    out = bridge.output()
    assert bridge.popen.returncode != 0
    assert 'refusing to start' in out and reason in out.lower() and name in out, out
    assert 'Traceback' not in out


def test_config_yaml_equals_declared_defaults():
    from sgi_bridge.bridge_config import PARAMETERS

    tree = yaml.safe_load(CONFIG.read_text())['/**']['ros__parameters']

    def flatten(node: dict, prefix: str = '') -> dict:
        out = {}
        for key, value in node.items():
            if isinstance(value, dict):
                out.update(flatten(value, f'{prefix}{key}.'))
            else:
                out[prefix + key] = value
        return out

    assert flatten(tree) == {spec.name: spec.default for spec in PARAMETERS}


def test_bridge_config_checks_and_never_shows_the_token():
    from sgi_bridge.bridge_config import BridgeConfig, check_parameter

    assert check_parameter('poll_period_s', 0.0) is None
    assert 'finite' in check_parameter('sync_period_s', float('inf'))
    assert 'must be a int' in check_parameter('calibration_samples', 2.5)
    assert 'empty' in check_parameter('frame_id', ' ')
    assert 'path' in check_parameter('device_url', 'http://127.0.0.1:8080/api')
    config = BridgeConfig.from_parameters({'autonomous.duty': 0.5}, token='hush-123')
    assert config.autonomous_duty == 0.5 and 'hush-123' not in repr(config)
    with pytest.raises(ValueError, match='autonomous.duty'):
        BridgeConfig.from_parameters({'autonomous.duty': 1.5})


def test_stream_check_counts_duplicates_gaps_and_backward_stamps():
    from sgi_bridge.stream_check import analyze_stream

    truth = {('b', s): 1_000_000 * s for s in range(10)}
    refs = {1_000_000 * s + 100: ('b', s) for s in range(10)}
    imu = [(1_000_000 * s + 500_000, 1_000_000 * s + 100) for s in (0, 1, 2, 2, 5, 4, 9)]
    stats = analyze_stream(imu, refs, truth)
    assert stats.duplicates == 1 and stats.stamps_not_increasing == 2
    assert stats.expected == 10 and stats.unique_seqs == 6 and stats.missing == 4
    assert stats.stamp_error_ms[0] == pytest.approx(0.0001)
    assert stats.latency_ms[2] == pytest.approx(0.5)


@pytest.mark.ros
def test_fault_timeline_healthy_stretches_complete_and_close_to_truth(tmp_path):
    # A jittered board through a reboot with a t_us wrap, slow replies, bad rows, 5xx, an
    # outage and oversized bodies (the bridge benchmark's timeline, 1 s phases). Before,
    # the half-period rule refused jittered rows in every stretch and stamps followed the
    # one-sided delays of the slow replies.
    from sgi_bridge.demo import run_fault_timeline

    result = run_fault_timeline(rate_hz=500, phase_s=1.0, seed=2, workdir=tmp_path,
                                log=lambda line: None)
    d = result.bridge_diagnostics
    # Where samples went when one is missing: the bridge's own counts (a subscriber starved
    # for seconds loses what the publisher's history no longer holds; the bridge says 0).
    table = '; '.join(f'{p.name} {p.published}/{p.valid} p99 {p.stamp_error_ms[1]:.2f} ms'
                      for p in result.phases) + (
        f'; bridge: dropped by ring {d.get("dropped by ring")}, lost on link '
        f'{d.get("lost on link")}, rejected {d.get("rejected total")}')
    assert result.duplicates == 0 and result.stamps_not_increasing == 0, table
    healthy = result.healthy
    assert healthy.valid > 3000 and healthy.published_fraction >= 0.999, table
    by_name = {p.name: p for p in result.phases}
    # Outage and reboot: the ring's backlog is fetched afterwards, nothing of them lost.
    for name in ('outage', 'reboot with t_us wrap', 'slow replies', '5xx'):
        assert by_name[name].published_fraction >= 0.999, table
    # Loose for 2 shared cores (the benchmark measures p99 < 1 ms).
    assert healthy.stamp_error_ms[1] < 3.0, table
    assert result.bridge_exit_code == 0


class _Sink:
    def __init__(self):
        self.samples: list[tuple[str, int, int]] = []  # (boot_id, seq, stamp_ns)
        self.lines: list[str] = []

    def publish_samples(self, samples, stamps_ns, scale, boot_id):
        self.samples.extend((boot_id, s.seq, st) for s, st in zip(samples, stamps_ns,
                                                                  strict=True))

    def publish_state(self, battery_v, pump_duty):
        pass

    def publish_triggered(self, record):
        pass

    def publish_gyro_bias(self, record):
        pass

    def log(self, level, text):
        self.lines.append(f'{level}: {text}')


def test_the_rings_backlog_is_published_at_start_and_after_a_reboot():
    # The board ran 1.5 s before the bridge: its ring (2048) still holds them all. The
    # bridge used to ask for the newest 256 samples first and lost the seconds before them.
    import numpy as np
    from sgi_bridge.bridge_config import BridgeConfig
    from sgi_bridge.bridge_worker import BridgeWorker
    from sgi_bridge.emulator import IntruderEmulator, IntruderEmulatorConfig

    emulator = IntruderEmulator(IntruderEmulatorConfig(rate_hz=1000, seed=9, drift_ppm=40.0,
                                                       loop_jitter=True)).start()
    sink = _Sink()
    worker = None
    try:
        assert wait_until(lambda: emulator.newest_seq >= 1500, 20)
        worker = BridgeWorker(BridgeConfig.from_parameters({'device_url': emulator.url}),
                              sink)
        worker.start()
        first_boot = emulator.boot_id
        assert wait_until(lambda: len(sink.samples) > 2500, 20)
        second_boot = emulator.reboot()
        assert wait_until(lambda: sum(b == second_boot for b, _, _ in sink.samples) > 500, 20)
    finally:
        if worker is not None:
            worker.stop()
        emulator.stop()
    # From the oldest buffered, none missing: seq 1 when the ring held more than one reply
    # (no ``after`` reaches seq 0, the contract's ``after`` is exclusive), seq 0 after the
    # reboot (the whole ring fits one reply).
    for boot, first in ((first_boot, 1), (second_boot, 0)):
        seqs = [s for b, s, _ in sink.samples if b == boot]
        assert seqs == list(range(first, first + len(seqs))), (boot, seqs[:5])
    # On the monotonic clock: the bridge's and the emulator's offsets to it were taken at
    # different instants (a wall-clock step between them would otherwise count as error).
    stamps = np.array([st - worker.host_clock.offset_ns for _, _, st in sink.samples])
    truth = np.array([emulator.true_sample_monotonic_ns(s, b) for b, s, _ in sink.samples])
    assert np.all(np.diff(stamps) > 0)
    # The backlog is stamped through the fit (held until five sync exchanges exist).
    backlog = np.abs(stamps - truth)[:1500]
    assert np.percentile(backlog, 99) < 2e6, np.percentile(backlog, 99)
    assert worker.dropped_in_ring == 0 and worker.lost_on_link == 0
    assert sum(worker.rejected.values()) == 0, worker.rejected
