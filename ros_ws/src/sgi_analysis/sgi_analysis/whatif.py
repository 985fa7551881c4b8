"""``whatif BAG --omega-start-dps 40:100:5``: when would each threshold have triggered?

For a passive trial (bladder off) the recorded IMU samples are what the controller would
have seen under any threshold up to its trigger, so running the controller's own rule
(:func:`sgi_common.control.rule.first_trigger_index` via
:func:`sgi_analysis.metrics.rule_trigger`, never a re-implementation) over them gives
t0 against omega_start. The rule's other settings (duty, debounce, latch, ...) are the ones
the trial's controller had (its recorded ``controller/state``), unless the bag has none.

A bag where the pump ran (threshold or ON) is refused unless ``--allow-active``: after its
recorded pump-on the motion is no longer the passive one, so rows whose t0 comes later are
marked ``after_recorded_pump_on``.

Writes ``whatif.csv``, ``whatif.json`` and ``whatif.png`` into ``--output`` (default
``whatif_<bag name>``). Exit 0, or 2 with the reason (bad bag, bad range, active trial).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import asdict, dataclass
import json
import math
from pathlib import Path
import sys

import numpy as np

from sgi_analysis.bag_io import TrialBag, load_trial
from sgi_analysis.errors import AnalysisConfigError, BadBagError
from sgi_analysis.figures import whatif_figure
from sgi_analysis.metrics import NS, analyze_trial, rule_trigger

MAX_POINTS = 10_000


@dataclass
class WhatIfRow:
    """One threshold: t0 (s since release, None if never reached) and that sample's rate."""

    omega_start_dps: float
    t0_s: float | None
    stamp_ns: int | None
    omega_dps: float | None
    after_recorded_pump_on: bool


def parse_range(text: str) -> list[float]:
    """``start:stop:step`` (stop included) or ``a,b,c``, deg/s; each value > 0."""
    try:
        if ':' in text:
            parts = [float(p) for p in text.split(':')]
            if len(parts) != 3:
                raise ValueError('expected start:stop:step')
            start, stop, step = parts
            if not step > 0 or stop < start:
                raise ValueError('need step > 0 and stop >= start')
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            if count > MAX_POINTS:
                raise ValueError(f'{count} values (more than {MAX_POINTS})')
            values = [start + i * step for i in range(count)]
        else:
            values = [float(p) for p in text.split(',') if p.strip()]
    except ValueError as exc:
        raise AnalysisConfigError(f'omega_start range {text!r}: {exc}') from exc
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise AnalysisConfigError(f'omega_start range {text!r}: values must be finite and > 0')
    return [round(v, 9) for v in values]


def pump_on_ns(trial: TrialBag) -> int | None:
    """When the pump was first on in this trial (trigger record, command, or duty), ns."""
    result = analyze_trial(trial).metrics
    candidates = [v for v in (result.t0_s, result.pump_command_on_s, result.pump_duty_on_s)
                  if v is not None]
    if not candidates:
        return None
    return trial.release_stamp_ns + int(round(min(candidates) / NS))


def what_if(trial: TrialBag, omega_start_dps: list[float], allow_active: bool = False
            ) -> list[WhatIfRow]:
    """t0 for every threshold in ``omega_start_dps`` over the recorded samples."""
    recorded_on = pump_on_ns(trial)
    if recorded_on is not None and not allow_active:
        raise AnalysisConfigError(
            f'{trial.path}: the pump ran in this trial (mode {trial.condition.get("mode")!r}, '
            f'on at {(recorded_on - trial.release_stamp_ns) * NS:.4f} s): not a passive '
            'trial; pass --allow-active to evaluate it up to that instant')
    rows = []
    for value in omega_start_dps:
        index, stamps = rule_trigger(trial, value)
        if index is None:
            # Never reached here; in an active trial the passive motion might have reached it.
            rows.append(WhatIfRow(value, None, None, None, recorded_on is not None))
            continue
        stamp = int(stamps[index])
        sample = int(np.searchsorted(trial.imu_stamp_ns, stamp))
        rows.append(WhatIfRow(
            value, (stamp - trial.release_stamp_ns) * NS, stamp,
            math.degrees(float(trial.imu_omega_z_rad_s[sample])),
            recorded_on is not None and stamp > recorded_on))
    return rows


def write_outputs(trial: TrialBag, rows: list[WhatIfRow], output: Path) -> list[Path]:
    output.mkdir(parents=True, exist_ok=True)
    data = [asdict(r) for r in rows]
    json_path = output / 'whatif.json'
    json_path.write_text(json.dumps({'bag': str(trial.path), 'trial_id': trial.trial_id,
                                     'condition': trial.condition, 'rows': data}, indent=1)
                         + '\n')
    csv_path = output / 'whatif.csv'
    with open(csv_path, 'w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(data[0]))
        writer.writeheader()
        for row in data:
            writer.writerow({k: '' if v is None else v for k, v in row.items()})
    png = whatif_figure([r.omega_start_dps for r in rows], [r.t0_s for r in rows],
                        f'what-if on {trial.trial_id}: t0 against omega_start',
                        output / 'whatif.png')
    return [csv_path, json_path, png]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='whatif', description=__doc__.split('\n\n')[0])
    p.add_argument('bag', type=Path, help='a passive trial bag (directory or .mcap)')
    p.add_argument('--omega-start-dps', default='40:100:5',
                   help='thresholds, deg/s: start:stop:step (stop included) or a,b,c')
    p.add_argument('--output', type=Path, default=None,
                   help='directory of the outputs (default whatif_<bag name>)')
    p.add_argument('--allow-active', action='store_true',
                   help='also evaluate a trial where the pump ran (rows after it are marked)')
    return p


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        values = parse_range(ns.omega_start_dps)
        trial = load_trial(ns.bag)
        rows = what_if(trial, values, ns.allow_active)
    except (BadBagError, AnalysisConfigError) as err:
        print(f'whatif: {err}', file=sys.stderr)
        return 2
    output = ns.output or Path(f'whatif_{trial.name}')
    paths = write_outputs(trial, rows, output)
    print(f'what-if on {trial.path} ({trial.trial_id}, condition {trial.condition})')
    print('omega_start_dps  t0_s     omega_dps')
    for r in rows:
        t0 = 'never' if r.t0_s is None else f'{r.t0_s:.4f}'
        w = '' if r.omega_dps is None else f'{r.omega_dps:+.1f}'
        flag = '  (after the recorded pump-on)' if r.after_recorded_pump_on else ''
        print(f'{r.omega_start_dps:15g}  {t0:7s}  {w}{flag}')
    print('wrote ' + ', '.join(str(p) for p in paths))
    return 0


if __name__ == '__main__':
    sys.exit(main())
