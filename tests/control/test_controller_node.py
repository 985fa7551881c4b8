"""controller_node as a real process, driven by a real rclpy node in the test process."""

from __future__ import annotations

import json
import math
import signal
import threading

from fixtures.lab_graph import call_resending
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest

pytestmark = pytest.mark.ros

PERIOD_NS = 2_000_000  # 500 Hz, the firmware's default rate
CROSSING_INDEX = 35    # omega_dps = 2 k + 1: 69 deg/s at k = 34, 71 deg/s at k = 35


BRIDGE_STATUS = 'sgi_bridge: intruder link'


class ControllerHarness:
    """Topics and services of one controller_node, seen from the test node.

    With ``pump_owner`` the test node also plays the pump's owner the way the bridge does
    (decision 008): it grants ``pump/claim``, records ``controller/heartbeat``, and reports
    each commanded duty back on ``pump/duty`` (``board_follows`` False: a board that stays on).
    """

    def __init__(self, spinning, pump_owner: bool = True) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import SetParameters
        from sensor_msgs.msg import Imu, TimeReference
        from sgi_common.ros.qos import QosKind, profile
        from std_msgs.msg import Float32, String
        from std_srvs.srv import Trigger

        node = spinning.node
        self.node = node
        self.lock = threading.Lock()
        self.pump: list[float] = []
        self.triggers: list[dict] = []
        self.states: list[dict] = []
        self.diagnostics: list = []
        self.imu_pub = node.create_publisher(Imu, 'imu/data_raw', profile(QosKind.STREAM))
        self.release_pub = node.create_publisher(TimeReference, 'release',
                                                 profile(QosKind.LATCHED))
        node.create_subscription(Float32, 'pump/command', self._on_pump, 10)
        node.create_subscription(String, 'controller/trigger',
                                 lambda m: self._append(self.triggers, json.loads(m.data)),
                                 profile(QosKind.LATCHED))
        node.create_subscription(String, 'controller/state',
                                 lambda m: self._append(self.states, json.loads(m.data)),
                                 profile(QosKind.LATCHED))
        node.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self._append(self.diagnostics, m), 10)
        self.arm_client = node.create_client(Trigger, 'controller/arm')
        self.disarm_client = node.create_client(Trigger, 'controller/disarm')
        self.params_client = node.create_client(SetParameters, '/controller_node/set_parameters')
        self.claims: list[bool] = []
        self.heartbeats: list[dict] = []
        self.board_follows = True
        if pump_owner:
            from std_srvs.srv import SetBool
            self.duty_pub = node.create_publisher(Float32, 'pump/duty', 10)
            node.create_service(SetBool, 'pump/claim', self._on_claim)
            node.create_subscription(String, 'controller/heartbeat',
                                     lambda m: self._append(self.heartbeats, json.loads(m.data)),
                                     10)

    def _append(self, target: list, item) -> None:
        with self.lock:
            target.append(item)

    def _on_pump(self, msg) -> None:
        self._append(self.pump, float(msg.data))
        if hasattr(self, 'duty_pub'):
            from std_msgs.msg import Float32
            duty = float(msg.data) if self.board_follows else 1.0
            self.duty_pub.publish(Float32(data=duty))

    def _on_claim(self, request, response):
        self._append(self.claims, bool(request.data))
        response.success = True
        response.message = 'session 5e55' if request.data else 'released; pump off'
        return response

    def call(self, client, request, timeout: float = 10.0, resend_after: float | None = None):
        """The reply within ``timeout`` s. ``resend_after`` (s; idempotent services only):
        send again when no reply came that long (a server hears requests before its replies
        reach a new client: a first reply can be lost)."""
        assert client.wait_for_service(timeout_sec=scaled(timeout)), client.srv_name
        return call_resending(client, request, scaled(timeout), resend_after)

    def arm(self):
        from std_srvs.srv import Trigger
        return self.call(self.arm_client, Trigger.Request())

    def disarm(self):
        from std_srvs.srv import Trigger
        return self.call(self.disarm_client, Trigger.Request())

    def set_parameter(self, name: str, value):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[Parameter(name, value=value)
                                                    .to_parameter_msg()])
        return self.call(self.params_client, request, resend_after=3.0).results[0]

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def publish_release(self, stamp_ns: int) -> None:
        from sensor_msgs.msg import TimeReference
        msg = TimeReference()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.time_ref = msg.header.stamp
        msg.source = 'test'
        self.release_pub.publish(msg)

    def publish_imu(self, stamp_ns: int, omega_z_rad_s: float) -> None:
        from sensor_msgs.msg import Imu
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = 'sgi_imu'
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity.z = omega_z_rad_s
        self.imu_pub.publish(msg)

    def wait_connected(self, timeout: float = 15.0) -> None:
        assert wait_until(lambda: self.imu_pub.get_subscription_count() >= 1
                          and self.release_pub.get_subscription_count() >= 1, timeout)
        assert wait_until(lambda: len(self.snapshot('states')) >= 1, timeout)

    def diagnostic(self, key: str, status_name: str = 'sgi_control: controller') -> str | None:
        """Newest value of ``key`` in a diagnostics status (default: the controller's)."""
        for msg in reversed(self.snapshot('diagnostics')):
            for status in msg.status:
                if status.name == status_name:
                    for pair in status.values:
                        if pair.key == key:
                            return pair.value
        return None

    def snapshot(self, name: str) -> list:
        with self.lock:
            return list(getattr(self, name))


def start_controller(launcher, **params):
    defaults = {'placement': 'offboard', 'imu_silence_timeout_s': 5.0}
    defaults.update(params)
    proc = launcher.ros_run('sgi_control', 'controller_node', params=defaults)
    proc.wait_for_output(r'controller ready')
    return proc


def test_offboard_pump_follows_the_crossing_sample_and_t0_is_from_release(launcher, ros_node):
    start_controller(launcher)
    harness = ControllerHarness(ros_node)
    harness.wait_connected()
    armed = harness.arm()
    assert armed.success, armed.message
    release_ns = harness.now_ns()
    harness.publish_release(release_ns)
    assert wait_until(lambda: any(s['armed'] for s in harness.snapshot('states')), 10)
    first_stamp = release_ns + PERIOD_NS
    stamps = [first_stamp + k * PERIOD_NS for k in range(60)]
    for k, stamp in enumerate(stamps[:CROSSING_INDEX]):
        harness.publish_imu(stamp, math.radians(2.0 * k + 1.0))
        if k == 20:  # a corrupt sample: rejected and counted, neither trigger nor stamp
            harness.publish_imu(stamp + PERIOD_NS // 2, math.nan)
    # the controller has evaluated every sample below the threshold, and stayed off
    assert wait_until(lambda: harness.diagnostic('samples_accepted') == str(CROSSING_INDEX), 10)
    assert harness.diagnostic('rejected_non_finite') == '1'
    assert harness.snapshot('pump') == []
    for k, stamp in enumerate(stamps[CROSSING_INDEX:], start=CROSSING_INDEX):
        harness.publish_imu(stamp, math.radians(2.0 * k + 1.0))
    assert wait_until(lambda: harness.snapshot('triggers'), 10), 'no controller/trigger'
    trigger = harness.snapshot('triggers')[0]
    assert trigger['source'] == 'controller' and trigger['placement'] == 'offboard'
    assert trigger['agrees'] is None
    # the sample that triggers is exactly the first at or above 70 deg/s
    assert abs(trigger['stamp_ns'] - stamps[CROSSING_INDEX]) < 1000
    assert trigger['omega_dps'] == pytest.approx(2.0 * CROSSING_INDEX + 1.0)
    assert trigger['t0_s'] == pytest.approx((stamps[CROSSING_INDEX] - release_ns) * 1e-9,
                                            abs=1e-6)
    assert wait_until(lambda: harness.snapshot('pump') == [1.0], 10), harness.snapshot('pump')
    reply = harness.disarm()
    assert reply.success, reply.message
    assert wait_until(lambda: harness.snapshot('pump') == [1.0, 0.0], 10)
    assert len(harness.snapshot('triggers')) == 1


def test_parameters_are_rejected_with_reasons_and_frozen_while_armed(launcher, ros_node):
    start_controller(launcher)
    harness = ControllerHarness(ros_node)
    for name, value, words in [
        ('omega_start_dps', math.nan, 'omega_start_dps'),
        ('omega_start_dps', -5.0, ''),
        ('duty', 1.5, ''),
        ('mode', 'sometimes', 'mode'),
        ('placement', 'elsewhere', 'placement'),
        ('hysteresis_dps', 80.0, ''),
        ('debounce_samples', 0, ''),
        ('max_inflation_s', 0.0, 'max_inflation_s'),
    ]:
        result = harness.set_parameter(name, value)
        assert not result.successful, (name, value)
        assert result.reason and words in result.reason, (name, value, result.reason)
    accepted = harness.set_parameter('omega_start_dps', 60.0)
    assert accepted.successful, accepted.reason
    assert harness.arm().success
    frozen = harness.set_parameter('omega_start_dps', 50.0)
    assert not frozen.successful and 'armed' in frozen.reason
    assert not harness.arm().success  # arming twice is refused
    assert harness.disarm().success
    assert harness.set_parameter('omega_start_dps', 50.0).successful
    assert wait_until(lambda: harness.snapshot('states')
                      and harness.snapshot('states')[-1]['config']['omega_start_dps'] == 50.0,
                      10)


def test_imu_silence_while_armed_turns_pump_off_with_error_diagnostic(launcher, ros_node):
    from diagnostic_msgs.msg import DiagnosticStatus
    start_controller(launcher, imu_silence_timeout_s=0.3)
    harness = ControllerHarness(ros_node)
    harness.wait_connected()
    assert harness.arm().success
    now = harness.now_ns()
    for k in range(5):
        harness.publish_imu(now + k * PERIOD_NS, math.radians(100.0))
    # ... and then nothing: the IMU has gone silent.
    assert wait_until(lambda: harness.snapshot('pump')[:2] == [1.0, 0.0], 10), (
        harness.snapshot('pump'))

    def error_reported() -> bool:
        return any(status.level == DiagnosticStatus.ERROR and 'IMU' in status.message
                   for msg in harness.snapshot('diagnostics') for status in msg.status
                   if status.name == 'sgi_control: controller')

    assert wait_until(error_reported, 10)
    assert wait_until(lambda: harness.snapshot('states')[-1]['fault'] == 'imu_silence', 10)


def test_mode_on_pumps_at_arm_and_sigint_turns_pump_off(launcher, ros_node):
    proc = start_controller(launcher, mode='on', duty=0.7, max_inflation_s=30.0,
                            imu_silence_timeout_s=10.0)
    harness = ControllerHarness(ros_node)
    harness.wait_connected()
    assert wait_until(lambda: harness.node.count_publishers('pump/command') >= 1, 10)
    assert harness.arm().success
    assert wait_until(lambda: harness.snapshot('pump') == [pytest.approx(0.7)], 10)
    proc.popen.send_signal(signal.SIGINT)
    assert proc.popen.wait(timeout=scaled(15)) == 0, proc.output()[-2000:]
    assert wait_until(lambda: harness.snapshot('pump')[-1:] == [0.0], 10), (
        harness.snapshot('pump'))


def test_onboard_arms_the_real_bridge_and_agrees_with_the_device_trigger(
        launcher, ros_node, intruder_emulator):
    """Emulated board -> real bridge_node -> controller_node, onboard."""
    from sgi_bridge.motion import ScriptedRotation
    from sgi_bridge.stream_check import STAMP_OFFSET_KEY

    motion = ScriptedRotation()
    board = intruder_emulator(motion=motion, rate_hz=500, noise=False, seed=3)
    launcher.ros_run('sgi_bridge', 'bridge_node', params={'device_url': board.url})
    start_controller(launcher, placement='onboard', omega_start_dps=70.0, duty=0.9,
                     imu_silence_timeout_s=1.0, max_inflation_s=5.0)
    harness = ControllerHarness(ros_node, pump_owner=False)  # the bridge owns the pump
    # the bridge is streaming the board's IMU, so the controller's subscription sees samples
    assert wait_until(lambda: harness.node.count_publishers('imu/data_raw') >= 1, 20)
    harness.wait_connected()
    armed = harness.arm()
    assert armed.success, armed.message
    assert wait_until(lambda: board.pump_duty == 0.0 and board.triggered is None, 5)
    # The release instant goes out on the bridge's time scale (its stamps' offset from the
    # monotonic clock): the board's host time is this process's steady clock, anchored at
    # another moment, and a step of the wall clock in between would shift t0 by the step.
    assert wait_until(lambda: harness.diagnostic(STAMP_OFFSET_KEY, BRIDGE_STATUS), 10)
    bridge_offset_ns = int(harness.diagnostic(STAMP_OFFSET_KEY, BRIDGE_STATUS))
    board.release_now()
    harness.publish_release(board.release_host_ns - board.monotonic_offset_ns
                            + bridge_offset_ns)
    assert wait_until(lambda: harness.snapshot('triggers'), 15), 'no controller/trigger'
    record = harness.snapshot('triggers')[0]
    assert record['source'] == 'device' and record['placement'] == 'onboard'
    assert record['agrees'] is True, record
    device_seq, _device_t_us = board.triggered
    assert record['seq'] == device_seq
    # the firmware really switched the pump, at the duty the controller set through the bridge
    assert board.pump_duty == pytest.approx(0.9)
    assert abs(record['omega_dps']) >= 70.0
    expected_t0 = motion.first_time_above(70.0)
    assert record['t0_s'] == pytest.approx(expected_t0, abs=0.01)
    # onboard, the controller never commands the pump on itself (a POST would be a 409)
    assert all(duty == 0.0 for duty in harness.snapshot('pump'))
    reply = harness.disarm()
    assert reply.success, reply.message
    assert wait_until(lambda: board.pump_duty == 0.0 and board.triggered is None, 10)


def test_onboard_arm_is_refused_with_the_reason_when_the_firmware_cannot_do_it(
        launcher, ros_node):
    start_controller(launcher, placement='onboard', arm_timeout_s=0.5)
    harness = ControllerHarness(ros_node)
    assert harness.set_parameter('debounce_samples', 3).successful
    refused = harness.arm()
    assert not refused.success and 'debounce_samples=3' in refused.message
    assert harness.set_parameter('debounce_samples', 1).successful
    # no bridge in this graph: its parameter service never appears
    absent = harness.arm()
    assert not absent.success and '/bridge_node/set_parameters' in absent.message
    assert not any(s['armed'] for s in harness.snapshot('states'))


def test_a_release_message_after_the_crossing_samples_still_gives_t0(launcher, ros_node):
    """The release and the IMU come from two processes: the samples of the fall can reach the
    controller before the release message. The pump goes on at the crossing sample anyway, and
    the one trigger record waits for the release, which gives its t0."""
    start_controller(launcher)
    harness = ControllerHarness(ros_node)
    harness.wait_connected()
    armed = harness.arm()
    assert armed.success, armed.message
    release_ns = harness.now_ns()
    stamps = [release_ns + (k + 1) * PERIOD_NS for k in range(CROSSING_INDEX + 10)]
    for k, stamp in enumerate(stamps):
        harness.publish_imu(stamp, math.radians(2.0 * k + 1.0))
    assert wait_until(lambda: harness.snapshot('pump') == [1.0], 10), harness.snapshot('pump')
    assert harness.snapshot('triggers') == []  # no record without the release instant
    harness.publish_release(release_ns)
    assert wait_until(lambda: harness.snapshot('triggers'), 10), 'no controller/trigger'
    triggers = harness.snapshot('triggers')
    assert len(triggers) == 1
    assert abs(triggers[0]['stamp_ns'] - stamps[CROSSING_INDEX]) < 1000
    assert triggers[0]['t0_s'] == pytest.approx((stamps[CROSSING_INDEX] - release_ns) * 1e-9,
                                                abs=1e-6)


def test_sim_time_drives_t0_and_the_silence_timeout(launcher, ros_node):
    """With use_sim_time the node's clock is /clock: t0 and the silence timeout follow it."""
    from rosgraph_msgs.msg import Clock

    start_controller(launcher, use_sim_time=True, imu_silence_timeout_s=0.5)
    harness = ControllerHarness(ros_node)
    clock_pub = ros_node.node.create_publisher(Clock, '/clock', 10)
    sim_ns = 100_000_000_000  # 100 s of simulated time

    def publish_clock(t_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        clock_pub.publish(msg)

    assert wait_until(lambda: clock_pub.get_subscription_count() >= 1, 15)
    harness.wait_connected()
    publish_clock(sim_ns)
    # the controller must have taken this time before arming, or arm would be stamped 0
    assert wait_until(lambda: (publish_clock(sim_ns), harness.arm())[1].success, 10)
    harness.publish_release(sim_ns)
    assert wait_until(lambda: any(s['armed'] for s in harness.snapshot('states')), 10)
    stamps = [sim_ns + (k + 1) * PERIOD_NS for k in range(50)]
    for k, stamp in enumerate(stamps):
        publish_clock(stamp)
        harness.publish_imu(stamp, math.radians(2.0 * k + 1.0))
    assert wait_until(lambda: harness.snapshot('triggers'), 10)
    trigger = harness.snapshot('triggers')[0]
    assert trigger['t0_s'] == pytest.approx((CROSSING_INDEX + 1) * PERIOD_NS * 1e-9, abs=1e-6)
    assert wait_until(lambda: harness.snapshot('pump') == [1.0], 10)
    # the simulation's clock runs on with no IMU sample (10 ms steps, like a sim's /clock)
    sim_now = [stamps[-1]]

    def clock_runs_and_pump_is_off() -> bool:
        sim_now[0] += 10_000_000
        publish_clock(sim_now[0])
        return harness.snapshot('pump') == [1.0, 0.0]

    assert wait_until(clock_runs_and_pump_is_off, 20), harness.snapshot('pump')
    # ... and it took at least the timeout of simulated time to decide
    assert sim_now[0] - stamps[-1] >= 400_000_000
    assert wait_until(lambda: harness.snapshot('states')[-1]['fault'] == 'imu_silence', 10)


def test_mode_on_max_inflation_counts_on_the_imu_timeline_when_the_clock_lags(
        launcher, ros_node):
    """Sim time: /clock is best effort (depth 1) while the IMU is reliable, so the node clock
    can trail the newest IMU stamp. The pump-on instant of mode "on" (the arm) must not be
    taken from the trailing clock: max inflation is then checked against the IMU stamps and
    fired ~1 s (sim) after the arm in a graph trial, before the release."""
    from rosgraph_msgs.msg import Clock
    from sgi_common.records import LockstepAck
    from std_msgs.msg import String

    start_controller(launcher, mode='on', max_inflation_s=2.0, imu_silence_timeout_s=10.0,
                     use_sim_time=True)
    harness = ControllerHarness(ros_node)
    acks: list[int] = []
    ros_node.node.create_subscription(
        String, 'controller/ack',
        lambda m: harness._append(acks, LockstepAck.from_json(m.data).stamp_ns), 100)
    clock_pub = ros_node.node.create_publisher(Clock, '/clock', 10)
    harness.wait_connected()
    assert wait_until(lambda: clock_pub.get_subscription_count() >= 1, 10)
    lagging_clock = Clock()
    lagging_clock.clock.sec = 0
    lagging_clock.clock.nanosec = 500_000_000  # the node clock: 0.5 s
    clock_pub.publish(lagging_clock)
    first_ns = 3_000_000_000  # the IMU stamps: from 3.0 s
    assert wait_until(lambda: harness.node.count_subscribers('controller/ack') >= 1, 10)
    assert wait_until(lambda: acks or harness.publish_imu(first_ns, 0.0), 10)
    assert harness.arm().success
    assert wait_until(lambda: harness.snapshot('pump') == [1.0], 10)
    last_ns = first_ns + 1_000_000_000  # 1 s of samples after the arm: half the limit
    for k in range(1, 101):
        harness.publish_imu(first_ns + k * 10_000_000, 0.0)
    assert wait_until(lambda: last_ns in list(acks), 20), acks[-3:]
    assert harness.snapshot('pump') == [1.0]
    assert harness.snapshot('states')[-1]['inflation_spent'] is False


def test_arm_claims_the_pump_heartbeats_while_armed_and_disarm_releases(launcher, ros_node):
    start_controller(launcher)
    harness = ControllerHarness(ros_node)
    harness.wait_connected()
    assert harness.arm().success
    assert harness.snapshot('claims') == [True]
    assert wait_until(lambda: len(harness.snapshot('heartbeats')) >= 3, 10)
    beat = harness.snapshot('heartbeats')[-1]
    assert beat == {'session': '5e55', 'node': '/controller_node', 'armed': True}
    reply = harness.disarm()
    assert reply.success, reply.message
    assert harness.snapshot('claims') == [True, False]
    assert wait_until(lambda: harness.snapshot('heartbeats')[-1]['armed'] is False, 5)
    count = len(harness.snapshot('heartbeats'))
    # disarmed: no more heartbeats (the bridge's claim would expire, the pump go off)
    assert not wait_until(lambda: len(harness.snapshot('heartbeats')) > count, 0.5)


def test_arm_is_refused_without_a_pump_owner(launcher, ros_node):
    start_controller(launcher, arm_timeout_s=0.5)
    harness = ControllerHarness(ros_node, pump_owner=False)
    harness.wait_connected()
    refused = harness.arm()
    assert not refused.success and 'pump/claim' in refused.message, refused.message
    assert not any(s['armed'] for s in harness.snapshot('states'))


def test_disarm_fails_with_the_reason_when_the_board_keeps_the_pump_on(launcher, ros_node):
    from diagnostic_msgs.msg import DiagnosticStatus
    start_controller(launcher, mode='on', imu_silence_timeout_s=10.0, pump_off_timeout_s=0.5)
    harness = ControllerHarness(ros_node)
    harness.wait_connected()
    harness.board_follows = False  # the board reports duty 1 whatever it is told
    assert harness.arm().success
    assert wait_until(lambda: harness.snapshot('pump') == [1.0], 10)
    reply = harness.disarm()
    assert not reply.success
    assert 'not confirmed' in reply.message and '0.5 s' in reply.message, reply.message

    def error_reported() -> bool:
        return any(status.level == DiagnosticStatus.ERROR and 'not confirmed' in status.message
                   for msg in harness.snapshot('diagnostics') for status in msg.status
                   if status.name == 'sgi_control: controller')

    assert wait_until(error_reported, 10)
    # a board that follows again: the next trial's disarm succeeds
    harness.board_follows = True
    assert harness.arm().success
    reply = harness.disarm()
    assert reply.success, reply.message
