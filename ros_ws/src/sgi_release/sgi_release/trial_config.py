"""One trial's condition and settings from a YAML file and the ``trial`` arguments (no ROS).

A library module: the ``trial`` console script (:mod:`sgi_release.trial_cli`), the runner
node and the simulated graph trial all read the settings through it, so none of them imports
a command-line module.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
import time

from sgi_common.condition import Mode, Placement, SideWall
import yaml

from sgi_release.errors import TrialConfigError
from sgi_release.trial import RIG_BALLAST_UNITS_MAX, TrialCondition, TrialConfig, lab_condition

# Flags of the TrialConfig fields: (flag, field, type, help).
CONFIG_FLAGS = (
    ('--settle-omega-dps', 'settle_omega_dps', float, 'at rest: |omega| below this, deg/s'),
    ('--settle-time-s', 'settle_time_s', float, '... for this long (IMU stamps), s'),
    ('--timeout-s', 'timeout_s', float, 'stop waiting for rest this long after the release, s'),
    ('--min-wait-s', 'min_wait_s', float, 'never at rest earlier than this after release, s'),
    ('--bag-tail-s', 'bag_tail_s', float, 'keep recording until the IMU stream is this far '
     'past the rest, s'),
    ('--step-timeout-s', 'step_timeout_s', float, 'per service step, s'),
    ('--check-timeout-s', 'check_timeout_s', float, 'for every node and the IMU to appear, s'),
    ('--calibrate-timeout-s', 'calibrate_timeout_s', float, 'one gyro calibration call, s'),
    ('--calibrate-attempts', 'calibrate_max_attempts', int, 'gyro calibrations tried while '
     'the intruder is moving'),
    ('--calibrate-retry-s', 'calibrate_retry_s', float, 'pause between calibrations, s'),
    ('--on-inflate-s', 'on_inflate_s', float, 'mode on: the pump runs this long (IMU stamps '
     'from its on report) before the release, s'),
)


def load_trial_config(path: Path) -> TrialConfig:
    """TrialConfig from a YAML mapping of its fields (``config/trial.yaml``)."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise TrialConfigError(f'cannot read trial settings {path}: {exc}') from exc
    if not isinstance(data, dict):
        raise TrialConfigError(f'{path}: expected a mapping of trial settings, got {data!r:.80}')
    try:
        return replace(TrialConfig(), **data).validate()
    except TypeError as exc:
        raise TrialConfigError(f'{path}: {exc}') from exc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='trial', description='Run one SGI trial through the bridge, controller, '
        'recorder and release nodes (which must be running).')
    p.add_argument('--ballast', type=int, default=2,
                   help=f'ballast units of 21.64 g (0..{RIG_BALLAST_UNITS_MAX})')
    p.add_argument('--mode', choices=[m.value for m in Mode], default=Mode.THRESHOLD.value,
                   help='off: passive; on: pump on from the release; threshold: the rule')
    p.add_argument('--omega-start-dps', type=float, default=70.0,
                   help='|omega|_start of the threshold rule, deg/s')
    p.add_argument('--placement', choices=[q.value for q in Placement],
                   default=Placement.OFFBOARD.value,
                   help='where the rule runs: onboard (firmware) or offboard (controller)')
    p.add_argument('--side-wall', nargs='?', const=SideWall.LEFT.value,
                   default=SideWall.NONE.value, choices=[s.value for s in SideWall],
                   help='released next to a side wall: left (the default when the flag has '
                   'no value) or right; none: the cell centre')
    p.add_argument('--output-dir', type=Path, default=Path('runs'),
                   help='directory of the summary JSON <trial-id>.json')
    p.add_argument('--summary-path', type=Path, default=None,
                   help='write the summary here instead of <output-dir>/<trial-id>.json')
    p.add_argument('--trial-id', default=None, help='default: trial_<UTC time>')
    p.add_argument('--config', type=Path, default=None,
                   help='YAML of the trial settings (config/trial.yaml; flags override it)')
    d = TrialConfig()
    for flag, field, kind, text in CONFIG_FLAGS:
        p.add_argument(flag, dest=field, type=kind, default=None,
                       help=f'{text} (default {getattr(d, field)!r})')
    p.add_argument('--controller-node', default='controller_node',
                   help='name of the controller node whose parameters set the condition')
    p.add_argument('--bridge-node', default='bridge_node',
                   help='name of the bridge node whose request_timeout_s and poll_period_s '
                   "the controller's IMU-silence timeout must exceed (checked before the "
                   'hold; not checked when no such node runs, e.g. sim_node in its place)')
    return p


def parse(argv: list[str]) -> tuple[argparse.Namespace, TrialCondition, TrialConfig]:
    """Parse and validate; SgiReleaseError (TrialConfigError) names a bad value."""
    ns = build_parser().parse_args(argv)
    condition = lab_condition(ballast_units=ns.ballast, mode=ns.mode,
                              omega_start_dps=ns.omega_start_dps, placement=ns.placement,
                              side_wall=ns.side_wall)
    base = load_trial_config(ns.config) if ns.config else TrialConfig()
    given = {field: getattr(ns, field) for _f, field, _k, _t in CONFIG_FLAGS
             if getattr(ns, field) is not None}
    config = replace(base, **given).validate()
    if ns.trial_id is None:
        ns.trial_id = 'trial_' + time.strftime('%Y%m%d-%H%M%S', time.gmtime())
    return ns, condition, config


def condition_args(condition: TrialCondition) -> list[str]:
    """The ``trial`` arguments that give ``condition`` (the inverse of :func:`parse`'s)."""
    return ['--ballast', str(condition.ballast_units), '--mode', condition.mode.value,
            '--omega-start-dps', repr(condition.omega_start_dps),
            '--placement', condition.placement.value,
            '--side-wall', condition.side_wall.value]

