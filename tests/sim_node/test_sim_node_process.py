"""sim_node as a separate process (the installed executable), observed over real DDS.

The test process plays the controller of the lockstep handshake: for every imu/data_raw
sample it (1) publishes pump/command 1.0 at the first |omega_z| >= 70 deg/s and (2) acks the
sample on controller/ack (the JSON LockstepAck: the sample's stamp and the number of pump
commands sent so far), in that order, or the other way round (``ack_first``).
"""

import math
from pathlib import Path
import threading
import time

from fixtures.processes import wait_until
import pytest

pytestmark = pytest.mark.ros

RATE_HZ = 500
PERIOD_NS = 1_000_000_000 // RATE_HZ
START_S = 1.0
RELEASE_AT_S = 1.1
THRESHOLD_RAD_S = math.radians(70.0)
SMALL_SCENE = Path(__file__).with_name('small_scene.yaml')


def _sim_params(**overrides):
    params = {
        'plant': 'scripted', 'time_mode': 'lockstep', 'lockstep_wait_for_acker': True,
        'sim_start_time_s': START_S, 'release_at_s': RELEASE_AT_S, 'seed': 11,
        'imu.rate_hz': RATE_HZ, 'physics_duration_s': 0.7, 'actuation_delay_s': 0.004,
        'require_magnet_holding': False, 'require_imu': False,
        'require_gyro_calibration': False, 'require_recording': False,
    }
    params.update(overrides)
    return params


class ControllerStandIn:
    """Subscribes to the sim's outputs; acks every IMU sample after its pump decision."""

    def __init__(self, node, pump: bool = True, pump_at_ns: int | None = None,
                 ack_first: bool = False) -> None:
        from geometry_msgs.msg import PoseStamped
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, TimeReference
        from sgi_common.ros.qos import QosKind, profile
        from std_msgs.msg import Float32, String

        self._String, self._Float32 = String, Float32
        self._ack_first = ack_first
        self._pump_commands = 0
        self.node = node
        self.lock = threading.Lock()
        self.imu = []  # (stamp_ns, gyro xyz, accel xyz)
        self.clock_ns = []
        self.poses = []
        self.radius = []
        self.release_ns = []
        self.pump_sent_at_ns = None
        self._pump = pump
        self._pump_at_ns = pump_at_ns
        sensor = profile(QosKind.STREAM)
        latched = profile(QosKind.LATCHED)
        self._pump_pub = node.create_publisher(Float32, 'pump/command', 10)
        self._ack_pub = node.create_publisher(String, 'controller/ack', 100)
        self._entities = [
            self._pump_pub, self._ack_pub,
            node.create_subscription(Imu, 'imu/data_raw', self._on_imu, sensor),
            node.create_subscription(Clock, '/clock', self._on_clock, 100),
            node.create_subscription(PoseStamped, 'sim/pose', self._on_pose, 1000),
            node.create_subscription(Float32, 'sim/bladder_radius', self._on_radius, 1000),
            node.create_subscription(TimeReference, 'release', self._on_release, latched)]

    def _on_imu(self, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        w, a = msg.angular_velocity, msg.linear_acceleration
        with self.lock:
            self.imu.append((stamp, (w.x, w.y, w.z), (a.x, a.y, a.z)))
            due = (abs(w.z) >= THRESHOLD_RAD_S if self._pump_at_ns is None
                   else stamp >= self._pump_at_ns)
            command = self._pump and self.pump_sent_at_ns is None and due
            if command:
                self.pump_sent_at_ns = stamp
                self._pump_commands += 1
            if command and self._ack_first:
                # The ack overtakes its command by far more than DDS ever reorders them.
                self._ack(stamp)
                time.sleep(0.05)
                self._pump_pub.publish(self._Float32(data=1.0))
                return
            if command:
                self._pump_pub.publish(self._Float32(data=1.0))
            self._ack(stamp)

    def _ack(self, stamp_ns: int) -> None:
        from sgi_common.records import LockstepAck

        self._ack_pub.publish(self._String(data=LockstepAck(stamp_ns,
                                                            self._pump_commands).to_json()))

    def _on_clock(self, msg) -> None:
        with self.lock:
            self.clock_ns.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_pose(self, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        theta = 2.0 * math.atan2(msg.pose.orientation.z, msg.pose.orientation.w)
        with self.lock:
            self.poses.append((stamp, msg.pose.position.x, msg.pose.position.y, theta))

    def _on_radius(self, msg) -> None:
        with self.lock:
            self.radius.append(msg.data)

    def _on_release(self, msg) -> None:
        with self.lock:
            self.release_ns.append(msg.header.stamp.sec * 1_000_000_000
                                   + msg.header.stamp.nanosec)

    def close(self) -> None:
        """Stop listening and acking (the next run's stand-in must be the only acker)."""
        for entity in self._entities:
            if hasattr(entity, 'msg_type') and hasattr(entity, 'callback'):
                self.node.destroy_subscription(entity)
            else:
                self.node.destroy_publisher(entity)

    def samples_until(self, stamp_ns: int) -> bool:
        with self.lock:
            return bool(self.imu) and self.imu[-1][0] >= stamp_ns


def _run_trial(launcher, ros_node, until_s: float, pump: bool = True,
               pump_at_s: float | None = None, ack_first: bool = False, **overrides):
    stand_in = ControllerStandIn(ros_node.node, pump=pump, pump_at_ns=None if pump_at_s is None
                                 else round(pump_at_s * 1e9), ack_first=ack_first)
    sim = launcher.ros_run('sgi_sim', 'sim_node', params=_sim_params(**overrides))
    # The DEM plant prepares its bed once per machine (cached by scene and seed): minutes.
    sim.wait_for_output(r'sim_node ready', timeout=240)
    assert wait_until(lambda: stand_in.samples_until(round(until_s * 1e9)), timeout=90), (
        f'{len(stand_in.imu)} samples; sim log:\n{sim.output()[-3000:]}')
    assert sim.stop() == 0, sim.output()[-3000:]
    stand_in.close()
    return stand_in


def test_scripted_trial_clock_rate_pose_pump(launcher, ros_node):
    run = _run_trial(launcher, ros_node, until_s=1.6)
    stamps = [s[0] for s in run.imu]
    # IMU at the configured rate in SIM time: consecutive stamps one period apart.
    assert len(stamps) > 200
    gaps = {b - a for a, b in zip(stamps, stamps[1:], strict=False)}
    assert gaps == {PERIOD_NS}, sorted(gaps)[:5]
    # /clock advances with the samples, never backwards.
    assert run.clock_ns[-1] > run.clock_ns[0]
    assert all(b > a for a, b in zip(run.clock_ns, run.clock_ns[1:], strict=False))
    # Every sample stamp is a /clock instant (from the first /clock this subscriber got: its
    # /clock subscription may match a few samples after the IMU one).
    assert {s for s in stamps if s >= run.clock_ns[0]} <= set(run.clock_ns)
    # The release topic carries the modelled instant (received at 1.1 s + 4 ms delay).
    assert run.release_ns == [round((RELEASE_AT_S + 0.004) * 1e9)]
    # Pose published, theta turns CCW after the release.
    assert run.poses and run.poses[-1][3] > math.radians(5.0)
    # The pump command grew the bladder from 0.1 mm.
    assert run.pump_sent_at_ns is not None
    assert run.radius[0] == pytest.approx(1e-4) and max(run.radius) > 5e-3
    # Hanging at rest before the release: the accelerometer reads ~ +1 g on y.
    at_rest = [s for s in run.imu if s[0] < RELEASE_AT_S * 1e9]
    assert at_rest and all(abs(s[2][1] - 9.80665) < 0.2 for s in at_rest)


def test_lockstep_same_seed_gives_identical_imu_data(launcher, ros_node):
    first = _run_trial(launcher, ros_node, until_s=1.5)
    second = _run_trial(launcher, ros_node, until_s=1.5)
    a = {s[0]: s for s in first.imu}
    b = {s[0]: s for s in second.imu}
    common = sorted(set(a) & set(b))
    # Both runs cover the release and the trigger up to 1.5 s (a run goes on a little while
    # it is stopped; sample gaps would have been lockstep timeouts: none expected, but data
    # equality is what determinism means).
    low, until = max(min(a), min(b)), round(1.5e9)
    assert {t for t in a if low <= t <= until} == {t for t in b if low <= t <= until}
    assert common[0] < RELEASE_AT_S * 1e9
    assert first.pump_sent_at_ns == second.pump_sent_at_ns is not None
    assert [a[t] for t in common] == [b[t] for t in common]
    third = _run_trial(launcher, ros_node, until_s=1.3, seed=12)
    c = {s[0]: s for s in third.imu}
    assert [a[t] for t in sorted(set(a) & set(c))] != [c[t] for t in sorted(set(a) & set(c))]


def test_a_decision_reaches_the_plant_before_the_next_sample_in_any_delivery_order(
        launcher, ros_node):
    """The ack of the triggering sample arrives 50 ms before its pump command: the sim waits
    for the command the ack counts, so the bladder starts at the same sample and every IMU
    sample is the same as when the command comes first."""
    in_order = _run_trial(launcher, ros_node, until_s=1.4)
    ack_first = _run_trial(launcher, ros_node, until_s=1.4, ack_first=True)
    assert in_order.pump_sent_at_ns == ack_first.pump_sent_at_ns is not None
    a = {s[0]: s for s in in_order.imu}
    b = {s[0]: s for s in ack_first.imu}
    common = sorted(set(a) & set(b))
    assert common and common[-1] > in_order.pump_sent_at_ns + 50 * PERIOD_NS
    assert [a[t] for t in common] == [b[t] for t in common]
    # sim/bladder_radius has no stamp, and a subscription that matched late misses its first
    # messages (all still at the initial radius): compare from the growth on. That the growth
    # starts at the same sample is in the IMU equality above (the plant's motion reacts to
    # the pump).
    grown_in_order, grown_ack_first = _from_growth(in_order.radius), _from_growth(
        ack_first.radius)
    assert grown_in_order and grown_ack_first
    assert grown_in_order[:len(grown_ack_first)] == grown_ack_first[:len(grown_in_order)]


def _from_growth(radii: list[float]) -> list[float]:
    """The radii from the last one at the initial radius on (m)."""
    first_grown = next((k for k, r in enumerate(radii) if r > radii[0]), len(radii))
    return radii[max(0, first_grown - 1):]


def test_dem_plant_small_bed(launcher, ros_node):
    """The DEM plant (small cached bed): clock, rate, pose, pump -> bladder, determinism."""
    dem = {'plant': 'dem', 'dem.scene_file': str(SMALL_SCENE), 'dem.ballast': 2,
           'dem.bed_seed': 0, 'release_at_s': 1.02, 'physics_duration_s': 0.05,
           'sim_start_time_s': 1.0}
    first = _run_trial(launcher, ros_node, until_s=1.1, pump_at_s=1.04, **dem)
    stamps = [s[0] for s in first.imu]
    assert {b - a for a, b in zip(stamps, stamps[1:], strict=False)} == {PERIOD_NS}
    assert first.clock_ns[-1] >= round(1.1e9)
    # The intruder fell into the bed after the release (pose in sgi_cell: y of the CoM
    # starts at the intruder radius above the free surface).
    ys = [p[2] for p in first.poses]
    assert ys[0] == pytest.approx(0.02, abs=1e-3) and min(ys) < ys[0] - 1e-3
    # Pump on at 1.04 s (+4 ms actuation delay): the bladder grew to its cap (3 mm here).
    assert first.radius[0] == pytest.approx(1e-4) and max(first.radius) > 2e-3
    second = _run_trial(launcher, ros_node, until_s=1.1, pump_at_s=1.04, **dem)
    a = {s[0]: s for s in first.imu}
    b = {s[0]: s for s in second.imu}
    common = sorted(set(a) & set(b))
    low, until = max(min(a), min(b)), round(1.1e9)
    assert {t for t in a if low <= t <= until} == {t for t in b if low <= t <= until}
    assert [a[t] for t in common] == [b[t] for t in common]
