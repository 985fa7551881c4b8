"""The pump fails off and only the armed controller actuates (decision 008), with the real
processes: an intruder emulator in this process, bridge_node and controller_node as processes,
the test node as the trial runner (and, where a case says so, as a stray publisher)."""

from __future__ import annotations

import signal
import threading
import time

from fixtures.processes import wait_until
import pytest

# Two tests kill -9 a node: each test has a ROS domain of its own, away from their ghosts.
pytestmark = [pytest.mark.ros, pytest.mark.usefixtures('own_ros_domain')]

LEASE_MS = 1500            # the shipped pump_lease_ms


class Rig:
    """Emulator + bridge (+ controller) and the test node's clients."""

    def __init__(self, launcher, spinning, emulator, bridge_params=None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import Trigger

        self.launcher, self.node, self.board = launcher, spinning.node, emulator
        self.lock = threading.Lock()
        self.bridge_diag: dict[str, str] = {}
        self.controller_diag: dict[str, str] = {}
        params = {'device_url': emulator.url, 'diagnostics_period_s': 0.2,
                  'request_timeout_s': 1.0}
        params.update(bridge_params or {})
        self.bridge = launcher.ros_run('sgi_bridge', 'bridge_node', params=params)
        self.controller = None
        self.arm_client = self.node.create_client(Trigger, 'controller/arm')
        self.disarm_client = self.node.create_client(Trigger, 'controller/disarm')
        self.calibrate_client = self.node.create_client(Trigger, 'calibrate_gyro')

        def on_diag(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == 'sgi_bridge: intruder link':
                    with self.lock:
                        self.bridge_diag = {kv.key: kv.value for kv in status.values}
                elif status.name == 'sgi_control: controller':
                    with self.lock:
                        self.controller_diag = {kv.key: kv.value for kv in status.values}

        self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
        self.bridge.wait_for_output(r'intruder link up', timeout=30)

    def start_controller(self, **params):
        defaults = {'placement': 'offboard', 'imu_silence_timeout_s': 10.0}
        defaults.update(params)
        self.controller = self.launcher.ros_run('sgi_control', 'controller_node',
                                                params=defaults)
        self.controller.wait_for_output(r'controller ready')
        # These tests are about the pump failing off, not about discovery: arm once the
        # controller has found the bridge's pump/claim (it once took more than the arm's 3 s).
        assert wait_until(lambda: self.controller_value('pump_owner_found') == 'True', 30), (
            f'the controller did not find pump/claim: {self.controller_diag}')
        return self.controller

    def controller_value(self, key: str) -> str | None:
        with self.lock:
            return self.controller_diag.get(key)

    def call(self, client, timeout: float = 15.0, request=None):
        from std_srvs.srv import Trigger
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        future = client.call_async(request or Trigger.Request())
        assert wait_until(future.done, timeout), f'{client.srv_name} did not answer'
        return future.result()

    def arm(self):
        return self.call(self.arm_client)

    def disarm(self):
        return self.call(self.disarm_client)

    def diag_int(self, key: str) -> int:
        with self.lock:
            value = self.bridge_diag.get(key, '0')
        return int(value) if value.isdigit() else 0


def seconds_until_pump_off(board, start_s: float, limit_s: float) -> float | None:
    """The time from ``start_s`` until the board's pump is off (looked at every 2 ms)."""
    if not wait_until(lambda: board.pump_duty == 0.0, limit_s, interval=0.002):
        return None
    return time.monotonic() - start_s


def board_info(board):
    from sgi_bridge.firmware_client import IntruderClient
    with IntruderClient(board.url, timeout_s=2.0) as client:
        return client.info()


@pytest.fixture
def board(intruder_emulator):
    from sgi_bridge.motion import ScriptedRotation
    return intruder_emulator(motion=ScriptedRotation(), rate_hz=200, noise=False, seed=5)


def test_kill_9_of_the_controller_stops_the_pump_within_the_lease(launcher, ros_node, board):
    rig = Rig(launcher, ros_node, board)
    controller = rig.start_controller(mode='on', duty=0.8, max_inflation_s=30.0)
    armed = rig.arm()
    assert armed.success, armed.message
    assert wait_until(lambda: board.pump_duty == pytest.approx(0.8), 10)
    # the duty is leased on the board (contract 1.1) and the bridge renews it
    assert 0 < board_info(board).pump_lease_ms_left <= LEASE_MS
    assert wait_until(lambda: rig.diag_int('pump lease renewals') >= 2, 10)
    controller.popen.send_signal(signal.SIGKILL)
    killed_s = time.monotonic()
    elapsed = seconds_until_pump_off(board, killed_s, 5.0)
    assert elapsed is not None and elapsed <= LEASE_MS / 1000 + 0.2, elapsed
    assert wait_until(lambda: rig.diag_int('pump claims expired (heartbeat)') == 1, 10)
    assert rig.bridge.wait_for_output(r'heartbeat silent .* the controller is gone', 5)


def test_kill_9_of_the_bridge_stops_the_pump_by_the_board_lease(launcher, ros_node, board):
    rig = Rig(launcher, ros_node, board)
    rig.start_controller(mode='on', duty=0.6, max_inflation_s=30.0)
    assert rig.arm().success
    assert wait_until(lambda: board.pump_duty == pytest.approx(0.6), 10)
    rig.bridge.popen.send_signal(signal.SIGKILL)
    killed_s = time.monotonic()
    elapsed = seconds_until_pump_off(board, killed_s, 5.0)
    assert elapsed is not None and elapsed <= LEASE_MS / 1000 + 0.2, elapsed
    assert board.counters.get('pump_lease_expiries', 0) >= 1, board.counters


def test_sigterm_of_the_bridge_turns_the_pump_off_before_it_exits(launcher, ros_node, board):
    rig = Rig(launcher, ros_node, board, bridge_params={'pump_lease_ms': 10000})
    rig.start_controller(mode='on', duty=0.5, max_inflation_s=30.0)
    assert rig.arm().success
    assert wait_until(lambda: board.pump_duty == pytest.approx(0.5), 10)
    rig.bridge.popen.send_signal(signal.SIGTERM)
    stopped_s = time.monotonic()
    # a 10 s lease cannot explain this: the bridge's shutdown sent the off
    elapsed = seconds_until_pump_off(board, stopped_s, 5.0)
    assert elapsed is not None and elapsed < 2.0, elapsed
    assert rig.bridge.popen.wait(timeout=15) == 0, rig.bridge.output()[-2000:]
    assert 'pump off confirmed by the board' in rig.bridge.output()


def test_a_stray_publisher_cannot_switch_the_pump_on_disarmed_or_armed(
        launcher, ros_node, board):
    from std_msgs.msg import Float32

    rig = Rig(launcher, ros_node, board)
    stray = ros_node.node.create_publisher(Float32, 'pump/command', 10)
    assert wait_until(lambda: stray.get_subscription_count() >= 1, 10)
    # disarmed: nobody holds the claim
    for _ in range(3):
        stray.publish(Float32(data=1.0))
    assert wait_until(lambda: rig.diag_int('pump commands refused (not_claimed)') >= 3, 10)
    assert board.pump_duty == 0.0
    # a claim is refused while another node publishes pump/command: the stray goes first
    rig.start_controller(mode='threshold')
    # both publishers in the graph (the bridge's graph cache learns them at the same time)
    assert wait_until(lambda: len(ros_node.node.get_publishers_info_by_topic(
        '/pump/command')) >= 2, 10)
    refused = rig.arm()
    assert not refused.success and 'several nodes' in refused.message, refused.message
    ros_node.node.destroy_publisher(stray)
    assert wait_until(lambda: not ros_node.node.get_publishers_info_by_topic('/pump/command')
                      or all(i.node_name == 'controller_node' for i in
                             ros_node.node.get_publishers_info_by_topic('/pump/command')), 10)
    armed = rig.arm()
    assert armed.success, armed.message
    # armed (threshold, not triggered): a stray that appears now is refused too
    stray = ros_node.node.create_publisher(Float32, 'pump/command', 10)
    assert wait_until(lambda: stray.get_subscription_count() >= 1, 10)
    for _ in range(3):
        stray.publish(Float32(data=1.0))
    assert wait_until(lambda: rig.diag_int('pump commands refused (foreign_publisher)') >= 3,
                      10)
    assert board.pump_duty == 0.0
    assert rig.bridge.wait_for_output(r'pump/command 1 refused: pump/command is also '
                                      r'published by /test_\w+', 5)
    assert rig.disarm().success


def test_off_jumps_a_running_calibration(launcher, ros_node, board):
    # 2048 samples at 200 Hz: the board is busy calibrating for 10 s.
    rig = Rig(launcher, ros_node, board, bridge_params={'calibration_samples': 2048})
    rig.start_controller(mode='on', duty=1.0, max_inflation_s=30.0)
    assert rig.arm().success
    assert wait_until(lambda: board.pump_duty == 1.0, 10)
    from std_srvs.srv import Trigger
    assert rig.calibrate_client.wait_for_service(timeout_sec=10)
    calibration = rig.calibrate_client.call_async(Trigger.Request())
    assert wait_until(lambda: board.firmware.calibrating, 5)
    disarm_s = time.monotonic()
    reply = rig.disarm()
    assert reply.success, reply.message
    elapsed = seconds_until_pump_off(board, disarm_s, 5.0)
    assert elapsed is not None and elapsed < 1.0, elapsed
    assert board.firmware.calibrating and not calibration.done()


def test_disarm_fails_with_the_reason_when_the_board_answers_5xx(launcher, ros_node, board):
    rig = Rig(launcher, ros_node, board)
    rig.start_controller(mode='on', duty=0.9, max_inflation_s=30.0, pump_off_timeout_s=1.0)
    assert rig.arm().success
    assert wait_until(lambda: board.pump_duty == pytest.approx(0.9), 10)
    board.faults.error_probability = 1.0  # every request answered 500 / 503
    try:
        reply = rig.disarm()
        assert not reply.success
        assert 'not confirmed' in reply.message and '1 s' in reply.message, reply.message
    finally:
        board.faults.error_probability = 0.0
    # the bridge kept retrying: once the board answers again the pump goes off
    assert wait_until(lambda: board.pump_duty == 0.0, 5)
    assert rig.diag_int('pump off retries') >= 1


def test_onboard_arm_carries_max_on_ms_and_the_board_stops_the_pump_itself(
        launcher, ros_node, board):
    # The bridge would end the claim 3 s after the controller dies: the board stops first.
    rig = Rig(launcher, ros_node, board, bridge_params={'controller_heartbeat_timeout_s': 3.0})
    controller = rig.start_controller(placement='onboard', omega_start_dps=70.0,
                                      max_inflation_s=0.3, imu_silence_timeout_s=2.0)
    armed = rig.arm()
    assert armed.success, armed.message
    auto = board_info(board).autonomous
    assert auto.enabled and auto.max_on_ms == 300, auto
    controller.popen.send_signal(signal.SIGKILL)  # nothing on the PC stops the pump now
    board.release_now()
    assert wait_until(lambda: board.pump_duty > 0.0, 10), 'the board never triggered'
    on_s = time.monotonic()
    elapsed = seconds_until_pump_off(board, on_s, 3.0)
    assert elapsed is not None and elapsed < 0.3 + 0.2, elapsed
    assert board.counters.get('max_on_expiries', 0) == 1, board.counters
