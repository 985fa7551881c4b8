"""``campaign``: run a campaign file's trials one by one, prompting for the manual steps.

Each trial runs as its own ``trial`` process (a fresh ROS node each time; a crash of one
trial cannot take the campaign with it). The trial process gets its own session so that a
Ctrl-C at the terminal reaches only this program, which forwards exactly one SIGINT: the
trial then aborts through its cleanup (pump off, bag closed) and the campaign stops; run
the same command again to resume.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

from sgi_common.process import Supervised

from sgi_release.campaign import (
    MAX_INVALID_RERUNS,
    Campaign,
    PlannedTrial,
    load_campaign,
    plan_trials,
)
from sgi_release.errors import SgiReleaseError
from sgi_release.summary import read_summary_json
from sgi_release.trial import TrialConfig
from sgi_release.trial_config import condition_args

TRIAL_GRACE_S = 30.0  # a trial's cleanup after SIGINT: disarm + stop bag, a few seconds


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='campaign', description=__doc__.split('\n\n')[0])
    p.add_argument('plan', type=Path, help='campaign YAML (see config/campaign_example.yaml)')
    p.add_argument('--dir', type=Path, required=True,
                   help='campaign directory: progress file, trials/, failed/ (resumable)')
    p.add_argument('--yes', action='store_true',
                   help='answer every prompt automatically and stop at the first failed '
                   'trial (emulator / simulation runs)')
    p.add_argument('--controller-node', default='controller_node')
    p.add_argument('--check-timeout-s', type=float, default=20.0)
    p.add_argument('--max-invalid-reruns', type=int, default=MAX_INVALID_RERUNS,
                   help='run an invalid trial (a controller fault, an incomplete bag) again '
                   f'at most this many times before it counts as failed (default '
                   f'{MAX_INVALID_RERUNS}); invalid trials are never counted')
    p.add_argument('--dry-run', action='store_true', help='print the plan and exit')
    return p


def trial_argv(trial: PlannedTrial, summary_path: Path, plan_trial_config: TrialConfig,
               ns: argparse.Namespace) -> list[str]:
    """The ``trial`` process of one planned trial: its condition, the plan's settings."""
    t = plan_trial_config
    return [sys.executable, '-m', 'sgi_release.trial_cli', *condition_args(trial.condition),
            '--output-dir', str(summary_path.parent), '--summary-path', str(summary_path),
            '--trial-id', trial.trial_id, '--settle-omega-dps', repr(t.settle_omega_dps),
            '--settle-time-s', repr(t.settle_time_s), '--timeout-s', repr(t.timeout_s),
            '--min-wait-s', repr(t.min_wait_s), '--bag-tail-s', repr(t.bag_tail_s),
            '--step-timeout-s', repr(t.step_timeout_s),
            '--check-timeout-s', repr(ns.check_timeout_s),
            '--calibrate-attempts', str(t.calibrate_max_attempts),
            '--calibrate-timeout-s', repr(t.calibrate_timeout_s),
            '--calibrate-retry-s', repr(t.calibrate_retry_s),
            '--controller-node', ns.controller_node]


def main(args: list[str] | None = None) -> None:
    ns = build_parser().parse_args(args)
    try:
        plan = load_campaign(ns.plan)
    except SgiReleaseError as exc:
        print(f'campaign: {exc}', file=sys.stderr)
        sys.exit(2)
    if ns.dry_run:
        for trial in plan_trials(plan):
            print(trial.trial_id)
        sys.exit(0)

    def run_trial(trial: PlannedTrial, summary_path: Path) -> dict:
        # Its own session: a terminal Ctrl-C reaches only us; we forward one SIGINT. The
        # trial shares our terminal (its progress and summary lines are the operator's).
        child = Supervised.start(trial_argv(trial, summary_path, plan.trial, ns),
                                 name=trial.trial_id, new_session=True, stdin_devnull=False)
        try:
            code = child.wait()
        except KeyboardInterrupt:
            child.stop(grace_s=TRIAL_GRACE_S)
            raise
        try:
            return read_summary_json(summary_path)
        except SgiReleaseError:
            return {'outcome': 'failed', 'failed_step': 'trial process',
                    'failure': f'exit code {code}, no summary written'}

    def ask(prompt: str) -> str:
        if ns.yes:
            print(prompt + '[--yes]', flush=True)
            return ''
        return input(prompt)

    try:
        campaign = Campaign(plan, ns.dir, run_trial, ask, lambda s: print(s, flush=True),
                            time.monotonic, stop_on_failure=ns.yes,
                            max_invalid_reruns=ns.max_invalid_reruns)
        complete = campaign.run()
    except SgiReleaseError as exc:
        print(f'campaign: {exc}', file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, EOFError):
        print('\ncampaign interrupted; run the same command again to resume', flush=True)
        sys.exit(130)
    sys.exit(0 if complete else 1)


if __name__ == '__main__':
    main()
