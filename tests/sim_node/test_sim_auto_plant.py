"""plant auto through the graph: sim_node takes the rung the ladder chooses, says so, and
refuses with the reason when the scene lies outside what the table measured."""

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


def _table(path: Path, ballast: int) -> Path:
    """A table measured at ``ballast`` units only, in which the ROM is 1 deg from the
    reference on both measured conditions."""
    rungs = {}
    for rung, error, cpu in (('default', 0.0, 80.0), ('rom', 1.0, 0.001)):
        rungs[rung] = {'description': rung, 'summary': {'cpu_s': cpu}, 'conditions': {
            name: _condition(error, cpu) for name in (f'b{ballast} off',
                                                      f'b{ballast} threshold 70')}}
    path.write_text(json.dumps({'rungs': rungs}))
    return path


def _graph_trial(tmp_path: Path, table_ballast: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', 'auto', '--ballast', '2',
         '--mode', 'off', '--physics-duration-s', str(PHYSICS_S), '--tolerance-rotation-deg',
         '5', '--error-table', str(_table(tmp_path / 'errors.json', table_ballast)),
         '--output-dir', str(tmp_path)], capture_output=True, text=True, timeout=240,
        env=dict(os.environ))


def test_auto_runs_the_rung_the_ladder_chooses_and_logs_why(tmp_path):
    proc = _graph_trial(tmp_path, 2)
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


def test_auto_refuses_a_scene_the_table_did_not_measure(tmp_path):
    proc = _graph_trial(tmp_path, 1)
    assert proc.returncode != 0
    log = (tmp_path / 'logs' / 'sim_node.log').read_text()
    assert 'no rung chosen' in log and 'measured for ballast [1] only' in log, log[-2000:]
