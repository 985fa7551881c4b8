"""The installed console scripts ``intruder_emulator`` and ``release_emulator`` as processes."""

from __future__ import annotations

import math
import signal

from fixtures.devices import write_token_file
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest
from sgi_bridge import errors
from sgi_bridge.emulator import read_truth_file
from sgi_bridge.firmware_client import IntruderClient, ReleaseClient

# Generous: the machine is shared and loaded; timeouts are tested on their own.
SLOW_OK_S = 5.0


def test_intruder_cli_serves_the_contract_and_exits_0(emulator_process, tmp_path):
    truth_path = tmp_path / 'truth.csv'
    proc, url = emulator_process.start_intruder(
        '--rate-hz', '1000', '--token-file', str(write_token_file(tmp_path, 'cli-token')),
        '--truth-file', str(truth_path),
        '--t-us-start', str(2 ** 32 - 1_000_000), '--seed', '5')
    with pytest.raises(errors.UnauthorizedError):
        IntruderClient(url, timeout_s=SLOW_OK_S).info()
    client = IntruderClient(url, token='cli-token', timeout_s=SLOW_OK_S)
    info = client.info()
    assert info.imu.rate_hz == 1000 and info.t_us >= 2 ** 32 - 1_000_000
    batch = client.samples(after=0, max_samples=50)
    assert wait_until(lambda: truth_path.is_file() and len(read_truth_file(truth_path)) > 50,
                      timeout=10.0)
    # On the monotonic clock both processes share (the client's exchanges are timed on it).
    truth = read_truth_file(truth_path, clock='monotonic')
    for row in batch.rows:
        assert (batch.boot_id, row[0]) in truth
        assert truth[(batch.boot_id, row[0])] <= client.last_exchange.t_recv_ns
    assert proc.stop() == 0
    assert 'Traceback' not in proc.output()


def test_release_cli_drives_the_intruder_cli_across_processes(emulator_process, tmp_path):
    token_file = str(write_token_file(tmp_path, 'r'))
    release_proc, release_url = emulator_process.start_release('--token-file', token_file)
    _, intruder_url = emulator_process.start_intruder(
        '--rate-hz', '500', '--motion', 'scripted', '--release-board', release_url,
        '--release-token-file', token_file, '--no-noise', '--gyro-bias-dps', '0', '0', '0')
    intruder = IntruderClient(intruder_url, timeout_s=SLOW_OK_S)
    intruder.set_autonomous(True, omega_start_dps=70.0)
    release = ReleaseClient(release_url, token='r', timeout_s=SLOW_OK_S)
    assert release.info().magnet_on
    after = intruder.samples(max_samples=1).last_seq
    release.set_magnet(False)
    assert wait_until(lambda: intruder.info().autonomous.triggered is not None, timeout=10.0)
    triggered = intruder.info().autonomous.triggered
    rows = intruder.samples(after=after, max_samples=1024).rows
    by_seq = {row[0]: row for row in rows}
    assert abs(by_seq[triggered.seq][7]) / 65.5 >= 70.0
    first_moving = min(row[0] for row in rows if row[7] != 0)
    # 70 deg/s is reached ~0.14 s after the magnet opened (70 samples at 500 Hz); the poll
    # of the release board adds a few ms.
    assert triggered.seq - first_moving == pytest.approx(
        0.6 / math.pi * math.asin(70 / (40 * math.pi / 1.2)) * 500, abs=2)
    assert intruder.info().pump_duty == 1.0
    release_proc.popen.send_signal(signal.SIGTERM)
    assert release_proc.popen.wait(timeout=scaled(15)) == 0, release_proc.output()


def test_bad_flag_value_exits_2_with_the_value(launcher):
    proc = launcher.ros_run('sgi_bridge', 'intruder_emulator', '--rate-hz', '300')
    assert wait_until(lambda: proc.popen.poll() is not None, timeout=20.0)
    assert proc.popen.returncode == 2
    assert 'rate_hz=300' in proc.output()
