"""sim_node behind the firmware HTTP contract, with the REAL bridge, controller and release
nodes in the loop (each its own process): the controller's pump command, sent through the
bridge over HTTP to the emulated board, reaches the simulated plant (the bladder grows)."""

import math

from fixtures.lab_graph import LabGraph, TopicLog, diagnostic_value, latched_qos, sensor_qos
from fixtures.processes import wait_until
import pytest

pytestmark = pytest.mark.ros


def test_http_mode_real_bridge_controller_release(launcher, ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float32, String

    graph = LabGraph(launcher, ros_node, tmp_path / 'bags')
    # The plant computes for 3 s after the release, not the 0.8 s a trial needs: the pump
    # command's trip (bridge poll, controller, bridge, HTTP) must land inside that window for
    # the bladder to grow, and on a loaded 2-core machine it can take longer than the 0.66 s
    # between the profile's threshold crossing (0.14 s) and 0.8 s.
    sim = launcher.ros_run('sgi_sim', 'sim_node', params={
        'interface': 'http', 'plant': 'scripted', 'seed': 3, 'physics_duration_s': 3.0})
    intruder_url = sim.wait_for_output(r'INTRUDER_URL (http://\S+)', timeout=60).group(1)
    release_url = sim.wait_for_output(r'RELEASE_URL (http://\S+)').group(1)
    imu = TopicLog(ros_node, Imu, 'imu/data_raw', sensor_qos())
    radius = TopicLog(ros_node, Float32, 'sim/bladder_radius', sensor_qos())
    poses = TopicLog(ros_node, PoseStamped, 'sim/pose', sensor_qos())
    triggers = TopicLog(ros_node, String, 'controller/trigger', latched_qos())
    diagnostics = TopicLog(ros_node, DiagnosticArray, '/diagnostics', 50)
    # Wall-clock loop on a shared 2-core machine: generous timeouts, so a scheduling stall
    # is not mistaken for a dead link or a silent IMU (this test is about the loop closing).
    launcher.ros_run('sgi_bridge', 'bridge_node', params={
        'device_url': intruder_url, 'request_timeout_s': 2.0})
    launcher.ros_run('sgi_control', 'controller_node', params={
        'placement': 'offboard', 'imu_silence_timeout_s': 2.0})
    release_node = launcher.ros_run('sgi_release', 'release_node', params={
        'device_url': release_url, 'require_magnet_holding': False,
        'require_gyro_calibration': False, 'require_recording': False})
    release_node.wait_for_output('release node ready')
    assert wait_until(lambda: len(imu.snapshot()) > 50, timeout=30), sim.output()[-2000:]
    # Arm only once the controller hears the bridge (armed and deaf = its silence fault).
    assert wait_until(lambda: int(diagnostic_value(
        diagnostics, 'sgi_control: controller', 'imu_messages') or 0) > 0, timeout=30)
    assert graph.trigger('controller/arm').success
    # The release node's IMU interlock needs its own imu/data_raw subscription served first.
    replies = []
    assert wait_until(lambda: replies.append(graph.trigger('magnet/release'))
                      or replies[-1].success, timeout=30), replies[-1].message
    # The trial: the bridge's samples show the rotation, the controller triggers on them,
    # its pump command goes over HTTP to the emulated board and into the plant.
    assert wait_until(lambda: triggers.snapshot(), timeout=30), sim.output()[-2000:]
    assert wait_until(lambda: any(m.data > 5e-3 for m in radius.snapshot()), timeout=30), (
        'bladder never grew; sim diagnostics: '
        f"duty {diagnostic_value(diagnostics, 'sgi_sim: sim node', 'pump_duty')}, "
        f"late commands {diagnostic_value(diagnostics, 'sgi_sim: sim node', 'late_commands')}, "
        f"frozen {diagnostic_value(diagnostics, 'sgi_sim: sim node', 'plant_frozen')}; "
        f'trigger {triggers.snapshot()[-1].data}')
    # (Topics arrive independently: under load the IMU backlog may trail the trigger.)
    assert wait_until(lambda: max(abs(m.angular_velocity.z) for m in imu.snapshot())
                      >= math.radians(70.0), timeout=30)
    assert wait_until(lambda: len(poses.snapshot()) > 300, timeout=30)
    theta = [2.0 * math.atan2(p.pose.orientation.z, p.pose.orientation.w)
             for p in poses.snapshot()]
    # CCW and never beyond the passive profile's 40 deg (how far short of it depends on the
    # wall-clock latency of the loop on this machine, so no tighter bound here).
    assert 0.0 < theta[-1] < math.radians(40.5)
