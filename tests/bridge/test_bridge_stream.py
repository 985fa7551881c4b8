"""The published stream against the emulator's ground truth, start-up parameter checks.

Bridge and emulator run as separate processes (as in the lab); the test process only
subscribes. Bounds are loose on purpose (2 shared cores): the benchmark measures.
"""

from __future__ import annotations

from pathlib import Path

from fixtures.processes import wait_until
import pytest
import yaml

TOKEN = 'stream-test-token-5c1d'
CONFIG = Path(__file__).resolve().parents[2] / 'ros_ws/src/sgi_bridge/config/bridge_node.yaml'


@pytest.mark.ros
@pytest.mark.parametrize('rate_hz', [1000, 500])
def test_stream_complete_monotonic_and_close_to_truth(rate_hz, launcher, emulator_process,
                                                      ros_node, tmp_path):
    from sgi_bridge.ros_conv import ImuStreamRecorder
    from sgi_bridge.stream_check import analyze_stream, read_truth_file

    truth_path = tmp_path / 'truth.csv'
    emulator, url = emulator_process.start_intruder(
        '--rate-hz', str(rate_hz), '--drift-ppm', '50', '--jitter-ms', '2', '--seed', '3',
        '--token', TOKEN, '--truth-file', str(truth_path))
    recorder = ImuStreamRecorder(ros_node.node)
    bridge = launcher.ros_run('sgi_bridge', 'bridge_node',
                              params={'device_url': url, 'token': TOKEN})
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
    stats = analyze_stream(imu, refs, read_truth_file(truth_path))

    assert stats.published_fraction >= 0.99, stats.summary()
    assert stats.duplicates == 0 and stats.stamps_not_increasing == 0, stats.summary()
    assert stats.unmatched == 0, stats.summary()
    # Loose: on 2 shared cores under load every sync exchange can be delayed by ms; the
    # benchmark measures the real figure (p99 < 1 ms on a quiet machine).
    assert stats.stamp_error_ms[1] < 10.0, stats.summary()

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
    config = BridgeConfig.from_parameters({'token': 'hush-123', 'autonomous.duty': 0.5})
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
