"""The installed ``prepare_bed`` console script: pours a (small) bed, then hits the cache."""

import json
import os
from pathlib import Path
import subprocess

import pytest

EXE = Path(__file__).resolve().parents[2] / 'ros_ws/install/sgi_dem/lib/sgi_dem/prepare_bed'
SMALL = ['--set', 'region_width_m=0.10', '--set', 'region_fill_height_m=0.03',
         '--set', 'grain_radius_min_m=0.002', '--set', 'intruder.radius_m=0.02',
         '--set', 'intruder.ballast_pos_body_m=[-0.012, 0.0]',
         '--set', 'pour.n_batches=1', '--set', 'pour.batch_settle_max_s=0.1',
         '--set', 'pour.relax_max_s=0.05']


def _run(args, cache):
    env = dict(os.environ, SGI_CACHE_DIR=str(cache))
    proc = subprocess.run([str(EXE), *args], capture_output=True, text=True, env=env,
                          timeout=240, check=False)
    return proc


@pytest.mark.skipif(not EXE.exists(), reason='sgi_sim not built (scripts/setup_env.sh)')
def test_prepare_bed_console_script_pours_then_hits_the_cache(tmp_path):
    first = _run(['--seeds', '5', '--quiet', '--progress-json', '--progress-every', '0.001',
                  *SMALL], tmp_path)
    assert first.returncode == 0, first.stderr
    lines = [json.loads(line) for line in first.stdout.strip().splitlines()]
    row = lines[-1]
    assert row['seed'] == 5 and not row['from_cache'] and row['n_grains'] > 50
    # While pouring: progress as JSON lines (what sim_campaign reads), before the bed's row.
    progress = [line['progress'] for line in lines[:-1]]
    assert progress and all(p['seed'] == 5 and p['phase'] for p in progress)
    assert progress[-1]['sim_s'] <= row['prep_sim_s'] + 1e-3  # printed to 1 ms
    assert Path(row['path']).is_file() and Path(row['path']).parent == tmp_path / 'beds'
    second = _run(['--seeds', '5', '--quiet', *SMALL], tmp_path)
    assert second.returncode == 0, second.stderr
    again = json.loads(second.stdout.strip().splitlines()[-1])
    assert again['from_cache'] and again['n_grains'] == row['n_grains']
    assert 'grains settled' not in second.stderr  # a cached bed: nothing poured
    # A bad value is refused with the reason, exit code 2.
    bad = _run(['--seeds', '5', '--set', 'plate_friction=-1', *SMALL], tmp_path)
    assert bad.returncode == 2 and 'plate_friction' in bad.stderr
