"""sim_node with a side wall (``dem.side_wall``), as a separate process over real DDS.

The tiny walled scene (tests/sim_node/small_scene.yaml with walls; its bed is poured once,
~2 s, and cached) runs in free time: the test only listens. The pose is in ``sgi_cell``
(origin above the release point); where the wall is in that frame comes from the node's
/diagnostics, so the disk's distance to the wall is measured from the pose topic.
"""

import math
from pathlib import Path

from fixtures.lab_graph import LabGraph, TopicLog, diagnostic_value, sensor_qos
from fixtures.processes import wait_until
import pytest

pytestmark = pytest.mark.ros

SMALL_SCENE = Path(__file__).with_name('small_scene.yaml')
GAP_M = 0.01
RELEASE_AT_S = 1.5


def _sim_status(diagnostics: TopicLog, key: str) -> str | None:
    return diagnostic_value(diagnostics, 'sgi_sim: sim node', key)


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_left_wall_places_the_intruder_gap_from_the_wall(launcher, ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sgi_dem.intruder import intruder_mass
    from sgi_dem.scene import SceneConfig

    scene = SceneConfig.from_yaml(str(SMALL_SCENE))
    radius = scene.intruder.radius_m
    com_x = intruder_mass(scene.intruder, 0).com_offset_body_m[0]  # theta = 0 when held
    poses = TopicLog(ros_node, PoseStamped, 'sim/pose', sensor_qos())
    diagnostics = TopicLog(ros_node, DiagnosticArray, '/diagnostics', 50)
    sim = launcher.ros_run('sgi_sim', 'sim_node', params={
        'plant': 'dem', 'dem.scene_file': str(SMALL_SCENE), 'dem.ballast': 0,
        'dem.bed_seed': 0, 'dem.side_wall': 'left', 'dem.side_wall_gap_m': GAP_M,
        # Slow until the test has a held pose (discovery may take seconds), then 1x.
        'time_mode': 'free', 'real_time_factor': 0.05, 'sim_start_time_s': 1.0,
        'release_at_s': RELEASE_AT_S, 'physics_duration_s': 0.1, 'truth_decimation': 5,
        'diagnostics_period_s': 0.2, 'require_magnet_holding': False, 'require_imu': False,
        'require_gyro_calibration': False, 'require_recording': False})
    sim.wait_for_output('sim_node ready', timeout=240)
    assert wait_until(lambda: poses.snapshot(), timeout=60), sim.output()[-3000:]
    graph = LabGraph(launcher, ros_node, tmp_path)
    assert graph.set_parameter('sim_node', 'real_time_factor', 1.0).successful
    assert wait_until(lambda: _sim_status(diagnostics, 'wall_x_cell_m'), timeout=30)
    assert _sim_status(diagnostics, 'side_wall') == 'left'
    wall_x = float(_sim_status(diagnostics, 'wall_x_cell_m'))
    assert float(_sim_status(diagnostics, 'release_x_region_m')) == pytest.approx(
        radius + GAP_M, abs=1e-6)
    # Poses from before the release (held) to after the physics window.
    assert wait_until(lambda: poses.snapshot() and _stamp_s(poses.snapshot()[-1])
                      > RELEASE_AT_S + 0.2, timeout=120), sim.output()[-3000:]
    held = [p for p in poses.snapshot() if _stamp_s(p) < RELEASE_AT_S]
    assert held, f'no pose before the release; first at {_stamp_s(poses.snapshot()[0])}'
    centre_x = held[0].pose.position.x - com_x  # CoM -> disk centre (theta = 0)
    assert centre_x - wall_x == pytest.approx(radius + GAP_M, abs=1e-6)

    # Released next to the wall, the disk never goes through it (rim stays >= the wall,
    # less a contact overlap); theta grows only from the CoM offset and the grains.
    def rim_gap(p) -> float:
        theta = 2.0 * math.atan2(p.pose.orientation.z, p.pose.orientation.w)
        centre = p.pose.position.x - com_x * math.cos(theta)
        return centre - radius - wall_x

    assert min(rim_gap(p) for p in poses.snapshot()) > -1e-4

    # A side other than none/left/right is refused with the reason (read-only or not).
    result = graph.set_parameter('sim_node', 'dem.side_wall', 'middle')
    assert not result.successful and "'middle'" in result.reason \
        and 'must be one of' in result.reason
    result = graph.set_parameter('sim_node', 'dem.side_wall_gap_m', 0.1)
    assert not result.successful and 'dem.side_wall_gap_m' in result.reason
    assert sim.stop() == 0, sim.output()[-3000:]


def test_bad_side_wall_at_start_exits_with_the_reason(launcher):
    sim = launcher.ros_run('sgi_sim', 'sim_node', params={
        'plant': 'dem', 'dem.side_wall': 'middle'})
    assert wait_until(lambda: sim.popen.poll() is not None, timeout=60), sim.output()[-2000:]
    assert sim.popen.returncode == 2
    out = sim.output()
    assert "dem.side_wall='middle'" in out and 'must be one of' in out, out[-2000:]
    # The scripted stand-in has no walls: a side wall with it is refused, not ignored.
    scripted = launcher.ros_run('sgi_sim', 'sim_node', params={
        'plant': 'scripted', 'dem.side_wall': 'left'})
    assert wait_until(lambda: scripted.popen.poll() is not None, timeout=60)
    assert scripted.popen.returncode == 2 and 'needs plant dem' in scripted.output()
