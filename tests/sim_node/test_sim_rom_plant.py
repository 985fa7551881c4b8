"""The ROM as sim_node's plant: a whole trial through the graph (sim_node, controller, recorder,
trial runner in their own processes) gives the ROM's own trajectory, recorded and analysed
like any other trial."""

import json
import math
import os
from pathlib import Path
import subprocess
import sys

from mcap_ros2.reader import read_ros2_messages
import pytest
from sgi_analysis.bag_io import load_trial
from sgi_analysis.metrics import analyze_trial
from sgi_common.condition import TrialCondition
from sgi_common.control.trial_controller import threshold_controller
from sgi_dem.rom.model import RomModel, load_coefficients
from sgi_dem.rom.trial import run_rom_trial
from sgi_dem.scene import default_scene

pytestmark = pytest.mark.ros

PHYSICS_S = 0.7


def _graph_trial(tmp_path: Path, mode: str) -> tuple[dict, Path]:
    proc = subprocess.run(
        [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', 'rom', '--ballast', '2',
         '--mode', mode, '--physics-duration-s', str(PHYSICS_S), '--output-dir',
         str(tmp_path)], capture_output=True, text=True, timeout=240, env=dict(os.environ))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads(next(Path(tmp_path).glob('*.json')).read_text())
    bag = next(Path(tmp_path, 'bags').rglob('*.mcap'))
    return summary, bag


def _rom_alone(mode: str):
    coefficients, _ = load_coefficients()
    model = RomModel(default_scene(), 2, coefficients)
    condition = TrialCondition(ballast_units=2, mode=mode, omega_start_dps=70.0)
    return run_rom_trial(model, condition, threshold_controller, duration_s=PHYSICS_S)


def test_a_passive_rom_trial_through_the_graph_is_the_rom_trial(tmp_path):
    summary, bag = _graph_trial(tmp_path, 'off')
    assert summary['outcome'] == 'ok'
    theta = []
    for message in read_ros2_messages(str(bag)):
        if message.channel.topic == '/sim/pose':
            q = message.ros_msg.pose.orientation
            theta.append(2.0 * math.atan2(q.z, q.w))
    alone = _rom_alone('off')
    # the same kernel steps, only chunked by the IMU period: the same final angle
    assert math.degrees(theta[-1]) == pytest.approx(alone.final_rotation_deg, abs=1e-6)
    metrics = analyze_trial(load_trial(bag.parent)).metrics
    assert metrics.rotation_deg == pytest.approx(alone.final_rotation_deg, abs=0.05)


def test_a_threshold_rom_trial_through_the_graph_triggers_like_the_rule(tmp_path):
    """The controller sees the sim's noisy, biased IMU, not the true omega: its trigger may
    come a sample or two from the rule's on the true omega."""
    summary, bag = _graph_trial(tmp_path, 'threshold')
    assert summary['outcome'] == 'ok'
    metrics = analyze_trial(load_trial(bag.parent)).metrics
    alone = _rom_alone('threshold')
    assert alone.t0_s is not None and metrics.t0_s is not None
    assert abs(metrics.t0_s - alone.t0_s) <= 0.006, (metrics.t0_s, alone.t0_s)
    assert metrics.rotation_deg == pytest.approx(alone.final_rotation_deg, abs=1.5)
