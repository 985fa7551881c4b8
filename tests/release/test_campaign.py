"""Campaign plan, manual steps and resume, with a fake trial runner (pure)."""

from pathlib import Path

import pytest
from sgi_release.campaign import (
    Campaign,
    is_finished,
    load_campaign,
    parse_campaign,
    pending_trials,
    plan_hash,
    plan_trials,
    save_state,
    summary_path,
)
from sgi_release.errors import CampaignConfigError, CampaignStateError
from sgi_release.summary import TrialSummary, write_summary_json

EXAMPLE = Path(__file__).resolve().parents[2] / 'ros_ws/src/sgi_release/config' \
    / 'campaign_example.yaml'

SMALL = {'name': 'small', 'repetitions': 4, 'placement': 'offboard', 'conditions': [
    {'ballast_units': 2, 'mode': 'off'},
    {'ballast_units': 1, 'mode': 'threshold', 'omega_start_dps': [60.0, 70.0]}]}


class Interrupted(Exception):
    """Stands for Ctrl-C in the middle of a trial."""


class FakeRunner:
    """Writes a summary like the trial CLI does; can fail or be interrupted on request."""

    def __init__(self, battery=lambda n: 8.5, fail_ids=(), interrupt_at=None):
        self.ran: list[str] = []
        self.battery = battery
        self.fail_ids = set(fail_ids)
        self.interrupt_at = interrupt_at

    def __call__(self, trial, path):
        if self.interrupt_at is not None and len(self.ran) == self.interrupt_at:
            raise Interrupted(trial.trial_id)
        self.ran.append(trial.trial_id)
        failed = trial.trial_id in self.fail_ids
        if failed:
            self.fail_ids.discard(trial.trial_id)
        summary = TrialSummary(trial.trial_id, trial.condition.to_dict(),
                               'failed' if failed else 'ok',
                               failed_step='release' if failed else None,
                               battery_end_v=self.battery(len(self.ran)))
        write_summary_json(path, summary)
        return summary.to_dict()


def make(tmp_path, runner, data=SMALL, answers=None, stop_on_failure=False):
    prompts: list[str] = []

    def ask(text):
        prompts.append(text)
        return answers.pop(0) if answers else ''

    clock = iter(range(0, 100000, 30))
    campaign = Campaign(parse_campaign(data), tmp_path, runner, ask, lambda s: None,
                        lambda: float(next(clock)), stop_on_failure=stop_on_failure)
    return campaign, prompts


def test_example_is_the_papers_design():
    plan = load_campaign(EXAMPLE)
    assert plan.repetitions == 10 and plan.battery_swap_every == 3
    labels = [c.label() for c in plan.conditions]
    assert 'b2-threshold-70-onboard' in labels and 'b2-on-onboard' in labels
    assert 'b0-threshold-70-onboard-wall' in labels
    assert len(plan_trials(plan)) == 10 * len(plan.conditions)


def test_plan_orders_repetitions_within_each_condition():
    trials = plan_trials(parse_campaign(SMALL))
    assert len(trials) == 12
    assert [t.trial_id for t in trials[:5]] == [
        '001_b2-off_r01', '002_b2-off_r02', '003_b2-off_r03', '004_b2-off_r04',
        '005_b1-threshold-60-offboard_r01']
    assert len({t.trial_id for t in trials}) == 12


@pytest.mark.parametrize('change, match', [
    ({'repetitions': 0}, 'repetitions'), ({'conditions': []}, 'conditions'),
    ({'conditions': [{'mode': 'sometimes'}]}, 'sometimes'),
    ({'conditions': [{'mode': 'off'}, {'mode': 'off'}]}, 'twice'),
    ({'colour': 'red'}, 'colour'), ({'trial': {'timeout_s': -1.0}}, 'timeout_s'),
    ({'battery_low_v': float('nan')}, 'battery_low_v')])
def test_bad_campaign_files_are_rejected(change, match):
    with pytest.raises(CampaignConfigError, match=match):
        parse_campaign({**SMALL, **change})


def test_manual_steps_battery_every_three_and_ballast_on_change(tmp_path):
    runner = FakeRunner()
    campaign, prompts = make(tmp_path, runner)
    assert campaign.run() is True
    assert len(runner.ran) == 12
    battery = [i for i, p in enumerate(prompts) if 'battery' in p]
    ballast = [p for p in prompts if 'ballast' in p]
    refills = [p for p in prompts if 'Refill' in p]
    assert len(refills) == 12
    assert ballast[0].startswith('Set the ballast to 2') and len(ballast) == 2
    assert len(battery) == 3  # before trials 4, 7, 10
    assert campaign.state.battery_swaps == 3


def test_low_battery_asks_for_a_swap_early(tmp_path):
    runner = FakeRunner(battery=lambda n: 7.0 if n == 1 else 8.5)
    campaign, prompts = make(tmp_path, runner)
    campaign.run()
    first_swap = next(p for p in prompts if 'battery' in p)
    assert '7.00 V < 7.4 V' in first_swap


def test_interrupted_campaign_resumes_without_redoing_or_losing_a_trial(tmp_path):
    plan = parse_campaign(SMALL)
    runner = FakeRunner(interrupt_at=5)
    campaign, _ = make(tmp_path, runner)
    with pytest.raises(Interrupted):
        campaign.run()
    done = [t.trial_id for t in plan_trials(plan) if is_finished(tmp_path, t)]
    assert done == runner.ran and len(done) == 5
    # A half-written summary (a crash while writing) does not count as finished.
    nxt = pending_trials(tmp_path, plan)[0]
    summary_path(tmp_path, nxt).write_text('{"outcome": "ok"')
    resumed_runner = FakeRunner()
    resumed, _ = make(tmp_path, resumed_runner)
    assert resumed.state.trials_on_battery == 2  # 5 trials, swap before the 4th
    assert resumed.run() is True
    assert set(resumed_runner.ran).isdisjoint(done)
    assert len(resumed_runner.ran) == 7
    assert all(is_finished(tmp_path, t) for t in plan_trials(plan))


def test_failed_trial_is_kept_aside_and_run_again(tmp_path):
    runner = FakeRunner(fail_ids={'002_b2-off_r02'})
    campaign, _ = make(tmp_path, runner)
    assert campaign.run() is True
    assert runner.ran.count('002_b2-off_r02') == 2
    assert (tmp_path / 'failed' / '002_b2-off_r02.1.json').is_file()
    assert campaign.failures == 1


def test_stop_on_failure_and_quit(tmp_path):
    runner = FakeRunner(fail_ids={'001_b2-off_r01'})
    campaign, _ = make(tmp_path, runner, stop_on_failure=True)
    assert campaign.run() is False
    campaign, _ = make(tmp_path, FakeRunner(), answers=['', 'q'])
    assert campaign.run() is False


def test_resume_with_another_plan_is_refused(tmp_path):
    campaign, _ = make(tmp_path, FakeRunner())
    save_state(tmp_path, campaign.state)
    with pytest.raises(CampaignStateError, match='new campaign directory'):
        make(tmp_path, FakeRunner(), data={**SMALL, 'repetitions': 5})


def test_a_directory_of_a_plan_from_before_walls_had_a_side_resumes():
    """The plan hash of a campaign file using ``side_wall: true`` is what it was when the
    side wall was a bool (e7a7... computed by that code): its directory still resumes; the
    new spelling, left, is the same plan."""
    legacy = {'name': 'legacy', 'repetitions': 2, 'placement': 'onboard', 'conditions': [
        {'ballast_units': 2, 'mode': 'off'},
        {'ballast_units': 1, 'mode': 'threshold', 'omega_start_dps': [60.0, 70.0]},
        {'ballast_units': 0, 'mode': 'off', 'side_wall': True}]}
    assert plan_hash(parse_campaign(legacy)) == 'e7a7b7547d1d3e1a'
    spelled = {**legacy, 'conditions': [*legacy['conditions'][:2],
                                        {'ballast_units': 0, 'mode': 'off', 'side_wall': 'left'}]}
    assert plan_hash(parse_campaign(spelled)) == 'e7a7b7547d1d3e1a'
    right = {**legacy, 'conditions': [*legacy['conditions'][:2],
                                      {'ballast_units': 0, 'mode': 'off', 'side_wall': 'right'}]}
    assert plan_hash(parse_campaign(right)) != 'e7a7b7547d1d3e1a'
    labels = [c.label() for c in parse_campaign(right).conditions]
    assert labels[-1] == 'b0-off-wall-right'


def test_the_campaign_refuses_more_ballast_than_the_rig_carries():
    with pytest.raises(CampaignConfigError, match='condition 1: ballast_units must be 0..3'):
        parse_campaign({'conditions': [{'ballast_units': 4, 'mode': 'off'}]})


def test_manual_steps_name_the_wall(tmp_path):
    data = {'name': 'w', 'repetitions': 1, 'conditions': [
        {'ballast_units': 0, 'mode': 'off', 'side_wall': 'right'},
        {'ballast_units': 0, 'mode': 'off'}]}
    campaign, prompts = make(tmp_path, FakeRunner(), data=data)
    assert campaign.run() is True
    walls = [p for p in prompts if 'release point' in p]
    assert walls[0].startswith('Move the release point next to the right side wall')
    assert walls[1].startswith('Move the release point to the cell centre')


class InvalidRunner(FakeRunner):
    """Trial ``trial_id`` comes out invalid (a controller fault) its first ``times`` runs."""

    def __init__(self, trial_id, times):
        super().__init__()
        self.invalid_id, self.times = trial_id, times

    def __call__(self, trial, path):
        summary = super().__call__(trial, path)
        if trial.trial_id == self.invalid_id and self.times > 0:
            self.times -= 1
            summary = TrialSummary(trial.trial_id, trial.condition.to_dict(), 'invalid',
                                   invalid_reasons=['controller fault imu_silence at t = '
                                                    '0.120 s (step wait_at_rest)'])
            write_summary_json(path, summary)
            summary = summary.to_dict()
        return summary


def test_an_invalid_trial_is_never_counted_and_is_run_again_even_with_yes(tmp_path):
    said = []
    runner = InvalidRunner('002_b2-off_r02', times=2)
    campaign = Campaign(parse_campaign(SMALL), tmp_path, runner, lambda _t: '', said.append,
                        lambda: 0.0, stop_on_failure=True)
    assert campaign.run() is True
    assert runner.ran.count('002_b2-off_r02') == 3
    assert sorted(p.name for p in (tmp_path / 'invalid').iterdir()) == [
        '002_b2-off_r02.1.json', '002_b2-off_r02.2.json']
    assert campaign.failures == 0 and campaign.state.invalid_reruns == 2
    assert any('INVALID (not counted): controller fault imu_silence' in s for s in said)
    assert said[-1].endswith('; 2 invalid trial(s) run again')


def test_an_invalid_trial_past_the_rerun_bound_counts_as_a_failure(tmp_path):
    runner = InvalidRunner('001_b2-off_r01', times=5)
    campaign = Campaign(parse_campaign(SMALL), tmp_path, runner, lambda _t: '', lambda s: None,
                        lambda: 0.0, stop_on_failure=True, max_invalid_reruns=1)
    assert campaign.run() is False
    assert runner.ran == ['001_b2-off_r01', '001_b2-off_r01']
    assert not is_finished(tmp_path, plan_trials(campaign.plan)[0])
    assert campaign.failures == 1 and campaign.state.invalid_reruns == 1


@pytest.mark.parametrize('condition, field', [
    ({'mode': 'threshold', 'omega_start_dps': []}, 'omega_start_dps'),
    ({'mode': 'off', 'ballast_units': []}, 'ballast_units')])
def test_an_empty_list_for_a_condition_field_is_refused_naming_it(condition, field):
    """``omega_start_dps: []`` expanded to no trial at all: the condition vanished from the
    campaign without a word."""
    data = {**SMALL, 'conditions': [{'mode': 'off'}, condition]}
    with pytest.raises(CampaignConfigError, match=f'condition 2: {field} is an empty list'):
        parse_campaign(data)
