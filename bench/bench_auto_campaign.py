"""The main job's campaign twice, side by side in one run: all on the DEM, then `plant: auto`.

    python bench/bench_auto_campaign.py [--jobs 2] [--no-write]

Both runs are ``sim_campaign`` on ``config/sim_campaign_main.yaml`` (2 ballast units, passive
and the bladder at 70 deg/s, 3 prepared beds: 6 trials through the whole graph), the second
with ``sim.plant: auto`` at sim_node's default tolerance, 5 deg of final rotation (the
ladder's choice, logged by each sim_node). Beds come from the cache (poured first if
missing, in the first run). Reports the wall time of each, the rung auto chose, and the
per-trial rotation of both (same beds): the choice's error as the campaign sees it.

Writes docs/BENCHMARKS.md (section auto_campaign).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

TOP = Path(__file__).resolve().parents[1]
MAIN = TOP / 'ros_ws' / 'src' / 'sgi_sim' / 'config' / 'sim_campaign_main.yaml'


def _run(campaign: Path, out: Path, jobs: int) -> float:
    start = time.monotonic()
    subprocess.run([sys.executable, '-m', 'sgi_sim.sim_campaign', str(campaign),
                    '--output-dir', str(out), '--jobs', str(jobs), '--no-report'], check=True)
    return time.monotonic() - start


def _trials(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / 'trials').glob('*.json'))}


def _rotation(summary: dict) -> float | None:
    return summary.get('rotation_deg')


def _deg(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.2f}'


def _chosen_rungs(out: Path) -> list[str]:
    rungs = []
    for log in sorted(out.rglob('sim_node.log')):
        match = re.search(r'plant auto: (\S+): ', log.read_text())
        if match:
            rungs.append(match.group(1))
    return rungs


def main() -> int:
    import yaml

    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--jobs', type=int, default=2)
    p.add_argument('--no-write', action='store_true')
    args = p.parse_args()
    from _report import machine_description, update_section

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    plan = yaml.safe_load(MAIN.read_text())
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix='sgi_auto_campaign_') as tmp:
        tmp = Path(tmp)
        dem_file = tmp / 'dem.yaml'
        dem_file.write_text(yaml.safe_dump(plan))
        auto_plan = {**plan, 'sim': {**plan['sim'], 'plant': 'auto'}}
        auto_file = tmp / 'auto.yaml'
        auto_file.write_text(yaml.safe_dump(auto_plan))
        wall_dem = _run(dem_file, tmp / 'dem', args.jobs)
        wall_auto = _run(auto_file, tmp / 'auto', args.jobs)
        dem, auto = _trials(tmp / 'dem'), _trials(tmp / 'auto')
        rungs = _chosen_rungs(tmp / 'auto')
    rows = [(trial_id, _rotation(summary), _rotation(auto[trial_id]) if trial_id in auto
             else None) for trial_id, summary in dem.items()]
    lines = [f"`sim_campaign` on config/sim_campaign_main.yaml ({len(dem)} trials through the "
             f'whole graph, --jobs {args.jobs}), then the same with `sim.plant: auto` at '
             f"sim_node's default 5 deg; one run, one machine ({machine_description()}), "
             f'load average (1 min) {load_before:.1f} before.', '',
             '| campaign | wall s | rung |', '|---|---|---|',
             f'| all DEM | {wall_dem:.0f} | default |',
             f"| plant auto | {wall_auto:.0f} | {', '.join(sorted(set(rungs))) or '?'} "
             f'(chosen in {len(rungs)} of {len(auto)} trials) |', '',
             f'auto / DEM wall time: {wall_auto / wall_dem:.2f}.', '',
             '| trial | rotation, DEM (deg) | rotation, auto (deg) |', '|---|---|---|']
    for trial_id, a, b in rows:
        lines.append(f'| {trial_id} | {_deg(a)} | {_deg(b)} |')
    text = '\n'.join(lines)
    print(text)
    if not args.no_write:
        update_section('auto_campaign', 'The main job on the DEM and with plant auto', text,
                       'bench/bench_auto_campaign.py')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
