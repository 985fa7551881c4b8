"""Every long-running executable ends on ONE SIGINT, promptly and with its normal exit code.

A hang test, not a timing test: the bound (6 s) is loose; a node that blocks in shutdown (an
HTTP call, a thread join, a non-daemon thread) would sit there until the launcher's SIGTERM.
"""

from __future__ import annotations

import signal
import subprocess

from fixtures.processes import ManagedProcess, ProcessLauncher
import pytest

pytestmark = pytest.mark.ros

EXIT_BOUND_S = 6.0


def _release_node(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    board = launcher.ros_run('sgi_bridge', 'release_emulator', '--seed', '7')
    url = board.wait_for_output(r'LISTENING (http://\S+)', 60.0).group(1)
    return launcher.ros_run('sgi_release', 'release_node',
                            params={'device_url': url}), 'release node ready'


def _bridge_node(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    board = launcher.ros_run('sgi_bridge', 'intruder_emulator', '--seed', '11')
    url = board.wait_for_output(r'LISTENING (http://\S+)', 60.0).group(1)
    return launcher.ros_run('sgi_bridge', 'bridge_node',
                            params={'device_url': url}), 'bridging'


def _controller_node(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    return launcher.ros_run('sgi_control', 'controller_node'), 'controller ready'


def _recorder_node(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    return launcher.ros_run('sgi_recording', 'recorder_node',
                            params={'output_dir': str(tmp_path / 'bags')}), 'recorder ready'


def _sim_node(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    return launcher.ros_run('sgi_sim', 'sim_node', params={
        'interface': 'topics', 'plant': 'scripted'}), 'sim_node ready'


def _sim_node_http(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    from fixtures.processes import wait_until
    from sgi_bridge.firmware_client import IntruderClient, ReleaseClient

    proc = launcher.ros_run('sgi_sim', 'sim_node', params={
        'interface': 'http', 'plant': 'scripted'})
    intruder_url = proc.wait_for_output(r'INTRUDER_URL (http://\S+)', 60.0).group(1)
    release_url = proc.wait_for_output(r'RELEASE_URL (http://\S+)', 60.0).group(1)
    # Released: the emulated board now samples the plant the sim worker steps.
    intruder, release = IntruderClient(intruder_url, timeout_s=5.0), ReleaseClient(
        release_url, timeout_s=5.0)
    try:
        after = intruder.samples(max_samples=1).last_seq
        release.set_magnet(False)
        assert wait_until(lambda: intruder.samples(max_samples=1).last_seq > after + 100, 30)
    finally:
        intruder.close()
        release.close()
    return proc, 'sim_node ready'


def _bag_play(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    from rclpy.serialization import serialize_message
    from sgi_recording.bag_writer import BagWriter, qos_profile
    from std_msgs.msg import Float32

    bag_dir = tmp_path / 'bag'
    t0_ns = 1_700_000_000 * 10 ** 9
    with BagWriter(bag_dir) as bag:
        bag.add_topic('/pump/command', 'std_msgs/msg/Float32', [qos_profile()])
        for k in range(3):
            bag.write('/pump/command', serialize_message(Float32(data=0.5)),
                      t0_ns + k * 10 ** 9)
    # Held until a subscriber comes (none will): it is up and waiting when SIGINT arrives.
    return launcher.ros_run('sgi_recording', 'bag_play', str(bag_dir),
                            '--wait-for-subscribers', '1'), 'bag_play ready'


def _trial_runner(launcher: ProcessLauncher, tmp_path) -> tuple[ManagedProcess, str]:
    # No boards in this graph: the runner is up and waiting in its first step.
    return launcher.ros_run('sgi_release', 'trial', '--output-dir', str(tmp_path)), \
        'check_boards'


STARTERS = {
    'bag_play': (_bag_play, 0),
    # An interrupted trial is aborted through its cleanup and reported with 130.
    'trial_runner_node': (_trial_runner, 130),
    'release_node': (_release_node, 0),
    'bridge_node': (_bridge_node, 0),
    'controller_node': (_controller_node, 0),
    'recorder_node': (_recorder_node, 0),
    'sim_node': (_sim_node, 0),
    'sim_node_http': (_sim_node_http, 0),
}


@pytest.mark.parametrize('name', sorted(STARTERS))
def test_one_sigint_ends_the_node(name, launcher, tmp_path):
    start, expected_code = STARTERS[name]
    proc, ready = start(launcher, tmp_path)
    proc.wait_for_output(ready, timeout=60.0)
    proc.popen.send_signal(signal.SIGINT)
    try:
        code = proc.popen.wait(timeout=EXIT_BOUND_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{name} still running {EXIT_BOUND_S} s after SIGINT:\n'
                    f'{proc.output()[-3000:]}')
    assert code == expected_code, proc.output()[-3000:]
