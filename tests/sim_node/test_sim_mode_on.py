"""Mode "on" through the whole simulated graph (``sgi_sim.graph_trial``, scripted reactive
plant, the controller at the lab's defaults): the controller switches the pump on at the arm
and the runner releases a fixed ``on_inflate_s`` later, the bladder full; the sim's board
must run it (``pump/duty`` > 0 through the fall), the plant must feel it from t = 0 (a
rotation well short of the passive profile's) and the analysis must not flag the trial."""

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
from sgi_bridge.motion import ScriptedRotation

pytestmark = pytest.mark.ros


def test_mode_on_runs_the_pump_from_the_arm_and_rotates_less_than_passive(tmp_path):
    proc = subprocess.run(
        [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', 'scripted', '--mode', 'on',
         '--output-dir', str(tmp_path)], capture_output=True, text=True, timeout=240,
        env=dict(os.environ))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    bags = list(Path(tmp_path, 'bags').rglob('*.mcap'))
    assert len(bags) == 1
    duty: list[tuple[int, float]] = []
    pump_off_ns: list[int] = []  # the disarm's pump/command 0 (the trial ends at rest)
    theta: list[float] = []
    radius: list[tuple[int, float]] = []
    release_ns = None
    for message in read_ros2_messages(str(bags[0])):
        topic, ros_msg = message.channel.topic, message.ros_msg
        if topic == '/pump/duty':
            duty.append((message.log_time_ns, ros_msg.data))
        elif topic == '/pump/command' and ros_msg.data == 0.0:
            pump_off_ns.append(message.log_time_ns)
        elif topic == '/release':
            release_ns = ros_msg.header.stamp.sec * 10 ** 9 + ros_msg.header.stamp.nanosec
        elif topic == '/sim/bladder_radius':
            radius.append((message.log_time_ns, ros_msg.data))
        elif topic == '/sim/pose':
            q = ros_msg.pose.orientation
            theta.append(2.0 * math.atan2(q.z, q.w))
    assert release_ns is not None and theta
    # Inflated for at least on_inflate_s (0.25 s) before the release, every time: the
    # summary records the board's pump-on; the release follows at the first sample past it
    # once the release node's status clears it (one status period at most), and the bladder
    # is at its full size by then.
    summary = json.loads(next(Path(tmp_path).glob('*.json')).read_text())
    assert -1.5 < summary['pump_on_s'] <= -0.25, summary['pump_on_s']
    full = max(r for _, r in radius)
    assert [r for t, r in radius if t <= release_ns][-1] == pytest.approx(full, rel=1e-3)
    profile = ScriptedRotation()
    # From the release to the end of the passive fall, or to the disarm if sooner (a pumped
    # intruder is at rest early, and the runner then disarms).
    end_ns = min([release_ns + round(profile.period_s * 1e9),
                  *[t for t in pump_off_ns if t > release_ns]])
    during_fall = [d for t, d in duty if release_ns <= t < end_ns]
    assert during_fall and min(during_fall) > 0.0, duty
    passive_rad = profile.passive_theta_rad(profile.period_s)
    assert 0.0 <= theta[-1] < 0.5 * passive_rad, (math.degrees(theta[-1]), proc.stdout[-2000:])
    metrics = analyze_trial(load_trial(bags[0].parent)).metrics
    assert metrics.mode == 'on'
    assert metrics.pump_duty_on_s is not None and metrics.pump_duty_on_s <= 0.0
    assert not [w for w in metrics.warnings if 'pump' in w], metrics.warnings
    assert metrics.rotation_deg < 0.5 * math.degrees(passive_rad)
