"""The threshold optimised per intruder: a dense omega_start sweep on the ROM, checked on the DEM.

    python bench/bench_threshold_map.py [--step 2] [--dem-check] [--no-write]

For 1, 2 and 3 ballast units the ROM (fitted coefficients, dt 1 ms, the lab's rule in the
kernel at 500 Hz, 0.7 s of physics) runs every omega_start from 10 to 250 deg/s in ``--step``
deg/s: final rotation against omega_start and against the trigger time t0 (the simulated
Fig. 3c). The optimum per ballast is the omega_start of the smallest |rotation|.

``--dem-check`` then runs the DEM reference tool (bench/dem_reference_trials.py, same beds
as every other reference trial) at each optimum and +-10 deg/s, and reports the DEM's mean
+- SE there and at every other threshold the reference holds for these ballasts, beside
the ROM's values: whether the optimum the ROM finds is the DEM's too.
The paper's plateau (60-80 deg/s for its intruder) is printed beside, not fitted to.

Writes docs/BENCHMARKS.md (section threshold_map), docs/results/threshold_map.json and
docs/results/threshold_map.png.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import re
import statistics
import subprocess
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

TOP = Path(__file__).resolve().parents[1]
RESULTS = TOP / 'docs' / 'results'
DURATION_S = 0.7
BALLASTS = (1, 2, 3)


def sweep(step_dps: float) -> dict:
    from sgi_common.condition import TrialCondition
    from sgi_dem.rom.model import RomModel, RomRangeError, load_coefficients
    from sgi_dem.rom.trial import simulate
    from sgi_dem.scene import default_scene

    coefficients, record = load_coefficients()
    thresholds = [10.0 + step_dps * k for k in range(int((250.0 - 10.0) / step_dps) + 1)]
    out: dict = {'thresholds_dps': thresholds, 'coefficients_fit': record.get('date'),
                 'ballast': {}}
    cpu0 = time.process_time()
    n = 0
    for ballast in BALLASTS:
        model = RomModel(default_scene(), ballast, coefficients)
        rows = []
        for mode, omega in [('off', 70.0), ('on', 70.0)] + [('threshold', w)
                                                            for w in thresholds]:
            n += 1
            try:
                o = simulate(model, TrialCondition(ballast_units=ballast, mode=mode,
                                                   omega_start_dps=omega), DURATION_S)
            except RomRangeError as exc:  # kept, and left out of the optimum
                rows.append({'mode': mode, 'omega_start_dps': omega, 'rotation_deg': None,
                             'drift_cm': None, 'depth_cm': None, 't0_s': None,
                             'outside_rom': str(exc)})
                continue
            rows.append({'mode': mode, 'omega_start_dps': omega,
                         'rotation_deg': o.final_rotation_deg, 'drift_cm': 100 * o.drift_m,
                         'depth_cm': 100 * o.z_max_m, 't0_s': o.t0_s})
        thr = [r for r in rows if r['mode'] == 'threshold']
        inside = [r for r in thr if r['rotation_deg'] is not None]
        if not inside:
            raise SystemExit(f'ballast {ballast}: every ROM trial left the ROM range '
                             f'({thr[0]["outside_rom"]})')
        best = min(inside, key=lambda r: abs(r['rotation_deg']))
        out['ballast'][str(ballast)] = {'off': rows[0], 'on': rows[1], 'threshold': thr,
                                        'optimum': best}
    out['rom_trials'] = n
    out['rom_cpu_s'] = time.process_time() - cpu0
    return out


def dem_check(result: dict, jobs: int) -> None:
    """Run the DEM reference tool at each optimum and +-10 deg/s (resumable), attach means."""
    names = []
    for ballast, entry in result['ballast'].items():
        best = entry['optimum']['omega_start_dps']
        for omega in (best - 10.0, best, best + 10.0):
            if omega > 0:
                names.append(f'b{ballast} threshold {omega:g}')
    subprocess.run([sys.executable, str(TOP / 'bench' / 'dem_reference_trials.py'),
                    '--jobs', str(jobs), '--conditions', *names], check=True)
    reference = json.loads((RESULTS / 'dem_reference_trials.json').read_text())
    # every threshold condition the reference holds for these ballasts (default bladder
    # angle), not only the check's: the DEM's own coarse map beside the ROM's
    pattern = re.compile(r'^b(\d+) threshold (\d+(?:\.\d+)?)$')
    held = {t['condition'] for t in reference['trials']
            if t.get('rung', 'default') == 'default' and pattern.match(t['condition'])
            and pattern.match(t['condition']).group(1) in result['ballast']}
    names = sorted(set(names) | held, key=lambda n: (int(pattern.match(n).group(1)),
                                                     float(pattern.match(n).group(2))))
    checks = []
    for name in names:
        trials = [t for t in reference['trials']
                  if t['condition'] == name and t.get('rung', 'default') == 'default']
        rot = [t['final_rotation_deg'] for t in trials]
        ballast = name.split()[0][1:]
        omega = float(name.split()[2])
        rom = next((r for r in result['ballast'][ballast]['threshold']
                    if abs(r['omega_start_dps'] - omega) < 1e-9), {'rotation_deg': None})
        checks.append({'condition': name, 'beds': len(rot), 'dem_mean': statistics.fmean(rot),
                       'dem_se': statistics.stdev(rot) / math.sqrt(len(rot))
                       if len(rot) > 1 else float('nan'), 'rom': rom['rotation_deg']})
    result['dem_check'] = checks


def _figure(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for ballast, entry in result['ballast'].items():
        thr = entry['threshold']
        w = [r['omega_start_dps'] for r in thr]
        rot = [math.nan if r['rotation_deg'] is None else r['rotation_deg'] for r in thr]
        line, = ax1.plot(w, rot, label=f'{ballast} ballast (ROM)')
        if entry['off']['rotation_deg'] is not None:
            ax1.axhline(entry['off']['rotation_deg'], color=line.get_color(), ls=':', lw=1)
        fired = [r for r in thr if r['t0_s'] is not None]
        ax2.plot([r['t0_s'] for r in fired], [r['rotation_deg'] for r in fired], '.',
                 color=line.get_color(), label=f'{ballast} ballast (ROM)')
        for c in result.get('dem_check', []):
            if c['condition'].startswith(f'b{ballast} '):
                ax1.errorbar(float(c['condition'].split()[2]), c['dem_mean'], yerr=c['dem_se'],
                             fmt='s', color=line.get_color(), capsize=3)
    ax1.axvspan(60, 80, color='0.9', label="paper's plateau (60-80 deg/s)")
    ax1.set_xlabel('omega_start (deg/s)')
    ax1.set_ylabel('final rotation (deg, CCW +)')
    ax1.set_title('dotted: passive; squares: DEM mean +- SE')
    ax1.legend(fontsize=8)
    ax2.set_xlabel('t0: pump start after the release (s)')
    ax2.set_ylabel('final rotation (deg)')
    ax2.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _deg(row: dict) -> str:
    return 'floor (outside the ROM)' if row['rotation_deg'] is None else \
        f"{row['rotation_deg']:.1f}"


def _markdown(result: dict) -> str:
    lines = [f"ROM sweep: {result['rom_trials']} trials ({len(result['thresholds_dps'])} "
             f"thresholds x {len(BALLASTS)} ballasts + passive and ON) in "
             f"{result['rom_cpu_s']:.2f} CPU s; coefficients fitted {result['coefficients_fit']}"
             f', {DURATION_S} s of physics each. Figure: docs/results/threshold_map.png.', '',
             '| ballast | passive rotation (deg) | ON rotation (deg) | optimum omega_start '
             '(deg/s) | rotation there (deg) | t0 there (s) | rotation at 70 deg/s (deg) |',
             '|---|---|---|---|---|---|---|']
    for ballast, e in result['ballast'].items():
        at70 = next(r for r in e['threshold'] if abs(r['omega_start_dps'] - 70.0) < 1e-9)
        best = e['optimum']
        t0 = 'n/a' if best['t0_s'] is None else f"{best['t0_s']:.3f}"
        lines.append(f"| {ballast} | {_deg(e['off'])} | {_deg(e['on'])} | "
                     f"{best['omega_start_dps']:g} | {_deg(best)} | {t0} | {_deg(at70)} |")
    if result.get('dem_check'):
        lines += ['', 'On the DEM (bench/dem_reference_trials.py, the same beds; the ROM optimum '
                  '+- 10 deg/s and every other threshold the reference holds): ', '',
                  '| condition | beds | DEM rotation mean ± SE (deg) | ROM (deg) |',
                  '|---|---|---|---|']
        for c in result['dem_check']:
            lines.append(f"| {c['condition']} | {c['beds']} | {c['dem_mean']:.1f} ± "
                         f"{c['dem_se']:.1f} | {_deg({'rotation_deg': c['rom']})} |")
        lines += ['', "The DEM's own optimum per ballast (the threshold of the smallest |mean "
                  "rotation| among those run) and the thresholds whose mean is within 2 SE of "
                  'zero:', '', '| ballast | DEM optimum (deg/s) | rotation there (deg) | within '
                  '2 SE of zero (deg/s) | ROM optimum (deg/s) |', '|---|---|---|---|---|']
        for ballast, entry in result['ballast'].items():
            rows = [c for c in result['dem_check'] if c['condition'].startswith(f'b{ballast} ')]
            if not rows:
                continue
            best = min(rows, key=lambda c: abs(c['dem_mean']))
            zero = [c['condition'].split()[2] for c in rows
                    if abs(c['dem_mean']) <= 2.0 * c['dem_se']]
            lines.append(f"| {ballast} | {best['condition'].split()[2]} | "
                         f"{best['dem_mean']:.1f} ± {best['dem_se']:.1f} | "
                         f"{', '.join(zero) or 'none'} | "
                         f"{entry['optimum']['omega_start_dps']:g} |")
    lines += ['', 'The paper reports a plateau of low rotation for 60-80 deg/s with its '
              'intruder and says the threshold must be optimised for the specific intruder; '
              'it is a comparison here, nothing is fitted to it.']
    return '\n'.join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--step', type=float, default=2.0, help='deg/s between thresholds')
    p.add_argument('--dem-check', action='store_true')
    p.add_argument('--jobs', type=int, default=1)
    p.add_argument('--no-write', action='store_true')
    args = p.parse_args()
    from _report import update_section

    result = sweep(args.step)
    if args.dem_check:
        dem_check(result, args.jobs)
    text = _markdown(result)
    print(text)
    if not args.no_write:
        (RESULTS / 'threshold_map.json').write_text(json.dumps(result, indent=1))
        _figure(result, RESULTS / 'threshold_map.png')
        update_section('threshold_map', 'The threshold optimised per intruder (ROM sweep, '
                       'DEM check)', text, 'bench/bench_threshold_map.py')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
