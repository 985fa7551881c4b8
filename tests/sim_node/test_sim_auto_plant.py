"""plant auto through the graph: sim_node takes the rung the ladder chooses, says so, and
refuses with the reason when no rung can be shown to meet the tolerance."""

import json
import math
import os
from pathlib import Path
import subprocess
import sys

from mcap_ros2.reader import read_ros2_messages
import pytest
from sgi_common.condition import TrialCondition
from sgi_common.control.trial_controller import threshold_controller
from sgi_dem.rom.model import RomModel, load_coefficients
from sgi_dem.rom.trial import run_rom_trial
from sgi_dem.scene import default_scene

pytestmark = pytest.mark.ros

PHYSICS_S = 0.7  # the ROM intruder is at rest by then: the same end state however chunked


def _condition(rotation_error_deg: float, cpu_s: float) -> dict:
    return {'beds': 3, 'cpu_s': cpu_s, 'cpu_ratio': None,
            'final_rotation_deg': {'mean': rotation_error_deg, 'se': 1.0, 'n': 3}}


def _table(path: Path) -> Path:
    """A table in which the ROM is 1 deg from the reference on both measured conditions and
    dt halved moves the reference by 0.5 deg."""
    rungs = {}
    for rung, error, cpu in (('default', 0.0, 80.0), ('dt_half', 0.5, 160.0),
                             ('rom', 1.0, 0.001)):
        rungs[rung] = {'description': rung, 'summary': {'cpu_s': cpu}, 'conditions': {
            name: _condition(error, cpu) for name in ('b2 off', 'b2 threshold 70')}}
    path.write_text(json.dumps({'rungs': rungs}))
    return path


def _graph_trial(tmp_path: Path, tolerance_deg: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', 'auto', '--ballast', '2',
         '--mode', 'off', '--physics-duration-s', str(PHYSICS_S), '--tolerance-rotation-deg',
         str(tolerance_deg), '--error-table', str(_table(tmp_path / 'errors.json')),
         '--output-dir', str(tmp_path)], capture_output=True, text=True, timeout=240,
        env=dict(os.environ))


def test_auto_runs_the_rung_the_ladder_chooses_and_logs_why(tmp_path):
    proc = _graph_trial(tmp_path, 5.0)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    log = (tmp_path / 'logs' / 'sim_node.log').read_text()
    assert 'plant auto: rom: the cheapest rung within tolerance' in log
    assert 'ROM plant: ballast 2' in log
    theta = [2.0 * math.atan2(m.ros_msg.pose.orientation.z, m.ros_msg.pose.orientation.w)
             for m in read_ros2_messages(str(next((tmp_path / 'bags').rglob('*.mcap'))))
             if m.channel.topic == '/sim/pose']
    coefficients, _ = load_coefficients()
    alone = run_rom_trial(RomModel(default_scene(), 2, coefficients),
                          TrialCondition(ballast_units=2, mode='off'), threshold_controller,
                          duration_s=PHYSICS_S)
    assert math.degrees(theta[-1]) == pytest.approx(alone.final_rotation_deg, abs=1e-6)


def test_auto_refuses_a_tolerance_below_the_references_own_error(tmp_path):
    proc = _graph_trial(tmp_path, 0.1)
    assert proc.returncode != 0
    log = (tmp_path / 'logs' / 'sim_node.log').read_text()
    assert 'no rung chosen' in log and 'own numerical error' in log, log[-2000:]
