"""sim_campaign end to end with a side-wall condition and a ``trial:`` block (DEM plant).

One trial of a tiny walled scene (tests/sim_node/small_scene.yaml: a few hundred grains;
its walled bed is poured once, ~2 s, and cached) through the installed console script:
campaign -> walled bed -> sim_graph_trial (sim_node, controller, recorder, runner) -> bag
-> report. The trial block must reach the runner: with ``settle_omega_dps`` above the
tiny intruder's peak (~180 deg/s) it is "quiet" from the release on (the default 5 deg/s
finds the rest at ~0.3 s); the bag's condition must say side_wall, and sim_node must have
placed the wall.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
import subprocess

import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

HERE = Path(__file__).resolve().parent
TOP = HERE.parents[1]
SMALL_SCENE = TOP / 'tests' / 'sim_node' / 'small_scene.yaml'
SETTLE_OMEGA_DPS = 1500.0  # the runner's default is 5 deg/s


@pytest.mark.timeout(400)
def test_side_wall_trial_runs_through_the_campaign_with_its_trial_block(tmp_path):
    campaign = tmp_path / 'walled.yaml'
    campaign.write_text(yaml.safe_dump({
        'name': 'side_wall_test', 'repetitions': 1,
        'trial': {'settle_omega_dps': SETTLE_OMEGA_DPS},
        'conditions': [{'ballast_units': 0, 'mode': 'off', 'side_wall': True}],
        'sim': {'plant': 'dem', 'bed_seeds': [0], 'physics_duration_s': 0.3,
                'scene_file': str(SMALL_SCENE), 'trial_timeout_s': 300,
                'side_wall': 'left', 'side_wall_gap_m': 0.01}}))
    out = tmp_path / 'out'
    exe = TOP / 'ros_ws' / 'install' / 'sgi_sim' / 'lib' / 'sgi_sim' / 'sim_campaign'
    results_md = tmp_path / 'RESULTS.md'
    done = subprocess.run([str(exe), str(campaign), '--output-dir', str(out), '--jobs', '1',
                           '--results-md', str(results_md)],
                          capture_output=True, text=True, timeout=380,
                          stdin=subprocess.DEVNULL)
    log = done.stdout[-4000:] + done.stderr[-2000:]
    assert done.returncode == 0, log
    # Its own walled bed: poured now (or found in the cache a previous run left).
    assert ('bed seed 0 (walled): ready' in done.stdout
            or 'bed seed 0 (walled): cached' in done.stdout), log

    (summary_file,) = (out / 'trials').glob('*.json')
    summary = json.loads(summary_file.read_text())
    assert summary['outcome'] == 'ok', summary
    assert summary['condition']['side_wall'] == 'left'  # the sim block's wall, by name
    assert summary['settle_time_s'] < 0.1, summary  # the runner used the campaign's block
    trial_dir = out / 'bags' / summary_file.stem
    config = yaml.safe_load((trial_dir / 'trial_config.yaml').read_text())
    assert config['settle_omega_dps'] == SETTLE_OMEGA_DPS
    sim_log = (trial_dir / 'logs' / 'sim_node.log').read_text()
    assert 'left side wall 0.01 m from the rim' in sim_log, sim_log[-2000:]

    # The analysis read the bag back as its own condition (the wall is part of the label).
    with open(out / 'report' / 'trials.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    assert [(r['condition'], r['side_wall']) for r in rows] == [('b0 off wall', 'True')]
    # The results note gives the side-wall conditions their own table.
    note = results_md.read_text()
    assert '### Side wall: released 1 cm from the left wall' in note, note
    assert '| b0 off wall | 1 |' in note, note
