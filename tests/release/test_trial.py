"""The trial state machine driven by a fake Actions and a fake clock."""

import json
import math

import pytest
from sgi_common.condition import ConditionError, TrialCondition
from sgi_release.errors import TrialConfigError, TrialStateError
from sgi_release.trial import Step, Trial, TrialConfig, check_rig_limits, lab_condition

RELEASE_NS = 100_000_000_000  # the release instant on the node clock


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class FakeActions:
    """Records the calls; answers each one from ``answers`` (step -> list of (ok, msg))."""

    def __init__(self, answers: dict | None = None, auto: bool = True) -> None:
        self.calls: list[str] = []
        self.metadata: list[dict] = []
        self.pending: dict[str, object] = {}
        self.answers = answers or {}
        self.auto = auto

    def _answer(self, name: str, done, default: str = '') -> None:
        self.calls.append(name)
        queue = self.answers.get(name)
        if queue == 'hang':
            self.pending[name] = done
            return
        ok, message = queue.pop(0) if queue else (True, default)
        if self.auto:
            done(ok, message)
        else:
            self.pending[name] = lambda: done(ok, message)

    def check_boards(self, done):
        self._answer('check_boards', done)

    def calibrate(self, done):
        self._answer('calibrate', done, '[1, 2, 3]')

    def arm(self, condition, done):
        self._answer('arm', done)

    def start_bag(self, done):
        self._answer('start_bag', done, '/tmp/bags/trial_0')

    def release(self, done):
        self._answer('release', done,
                     json.dumps({'stamp_ns': RELEASE_NS, 't_us': 912999, 'boot_id': 'ab'}))

    def disarm(self, done):
        self._answer('disarm', done)

    def stop_bag(self, done):
        self._answer('stop_bag', done)

    def write_metadata(self, record, done):
        self.metadata.append(record)
        self._answer('write_metadata', done)


def feed_profile(trial: Trial, clock: FakeClock, rate_hz: float = 500.0,
                 duration_s: float = 1.5, amplitude_dps: float = 104.72, period_s: float = 0.6):
    """The scripted passive rotation: A sin(pi t / T) for t <= T, then rest."""
    t0 = RELEASE_NS * 1e-9
    n = int(duration_s * rate_hz)
    for i in range(n):
        t = i / rate_hz
        w = math.radians(amplitude_dps * math.sin(math.pi * t / period_s)) if t <= period_s \
            else 0.0
        clock.now = 1000.0 + t
        trial.on_imu(t0 + t, w)
        trial.on_tick()
        if trial.finished:
            return i


def run_to_release(actions=None, condition=None, config=None):
    clock = FakeClock()
    clock.now = 1000.0
    actions = actions or FakeActions()
    trial = Trial(condition or TrialCondition(), actions, clock, config, trial_id='t1')
    trial.on_battery(8.6)
    trial.start()
    return trial, actions, clock


def test_happy_path_runs_every_step_in_order_and_summarizes():
    trial, actions, clock = run_to_release()
    assert trial.step is Step.WAIT_REST
    trial.on_trigger({'source': 'controller', 't0_s': 0.143, 'agrees': None,
                      'stamp_ns': RELEASE_NS + 143_000_000})
    feed_profile(trial, clock)
    trial.on_battery(8.5)
    assert trial.step is Step.DONE, (trial.failed_step, trial.failure)
    assert actions.calls == ['check_boards', 'calibrate', 'arm', 'start_bag', 'write_metadata',
                             'release', 'write_metadata', 'disarm', 'stop_bag']
    condition, summary_record = actions.metadata
    assert condition['name'] == 'trial_condition' and condition['mode'] == 'threshold'
    assert summary_record['name'] == 'trial_summary'
    s = trial.summary
    assert s.outcome == 'ok' and s.bag == '/tmp/bags/trial_0'
    # Integral of A sin(pi t/T) over [0, T] = 2 A T / pi = 40 deg for A = 104.72, T = 0.6.
    assert s.rotation_deg == pytest.approx(40.0, abs=0.1)
    assert s.peak_omega_dps == pytest.approx(104.72, abs=0.1)
    assert s.t0_s == 0.143 and s.trigger_source == 'controller'
    assert s.settled is True
    # |omega| < 5 deg/s from 0.6 - asin(5/104.72) * 0.6/pi = 0.5909 s on.
    assert s.settle_time_s == pytest.approx(0.5909, abs=0.003)
    assert s.battery_start_v == 8.6
    assert s.release_device_t_us == 912999


def test_bag_stays_open_until_the_stream_is_past_the_tail():
    trial, actions, clock = run_to_release()
    t0 = RELEASE_NS * 1e-9
    feed_profile(trial, clock, duration_s=0.95)  # at rest at ~0.89 s; tail not reached yet
    assert trial.step is Step.STOP_BAG and 'stop_bag' not in actions.calls
    end = trial._stamps_s[-1]
    trial.on_imu(end + 0.49, 0.0)
    assert 'stop_bag' not in actions.calls
    trial.on_imu(end + 0.5, 0.0)
    assert actions.calls[-1] == 'stop_bag' and trial.step is Step.DONE
    assert trial.summary.imu_samples == len(trial._stamps_s) and end - t0 < 0.95


def test_stalled_stream_closes_the_bag_after_the_tail_deadline():
    trial, actions, clock = run_to_release()
    feed_profile(trial, clock, duration_s=0.95)
    assert trial.step is Step.STOP_BAG
    clock.now += 2.1  # 2 x 0.5 s + 1 s
    trial.on_tick()
    assert trial.step is Step.DONE and actions.calls[-1] == 'stop_bag'


def test_interrupt_during_the_tail_still_closes_the_bag():
    trial, actions, clock = run_to_release()
    feed_profile(trial, clock, duration_s=0.95)
    trial.abort('interrupted by signal 2')
    assert trial.step is Step.FAILED and actions.calls[-1] == 'stop_bag'
    assert trial.summary.failure == 'interrupted by signal 2'


def test_interrupt_while_waiting_for_rest_turns_the_pump_off_and_closes_the_bag():
    trial, actions, clock = run_to_release()
    trial.abort('interrupted by signal 2')
    assert trial.failed_step is Step.WAIT_REST
    assert actions.calls[-3:] == ['disarm', 'write_metadata', 'stop_bag']
    assert trial.step is Step.FAILED


def test_clockwise_rotation_is_negative():
    trial, _, clock = run_to_release()
    feed_profile(trial, clock, amplitude_dps=-20.0)
    assert trial.summary.rotation_deg == pytest.approx(-20.0 * 2 * 0.6 / math.pi, abs=0.05)


def test_samples_before_the_release_are_not_integrated():
    trial, _, clock = run_to_release(FakeActions(auto=False))
    for step in ('check_boards', 'calibrate', 'arm', 'start_bag'):
        actions = trial._actions
        actions.pending.pop(step)()
    # Release requested; samples arrive, some stamped before the release instant.
    t0 = RELEASE_NS * 1e-9
    for i in range(-50, 10):
        trial.on_imu(t0 + i / 500, math.radians(50.0))
    trial._actions.pending.pop('release')()
    assert trial.step is Step.WAIT_REST
    feed_profile(trial, clock)  # stamps <= the last one are dropped, the rest integrate
    assert trial.summary.imu_samples > 0
    assert trial.summary.rotation_deg < 45.0


def test_at_rest_timeout_ends_the_trial_unsettled():
    trial, actions, clock = run_to_release()
    for i in range(3000):
        clock.now = 1000.0 + i * 0.002
        trial.on_imu(RELEASE_NS * 1e-9 + i * 0.002, math.radians(30.0))  # never at rest
        trial.on_tick()
        if trial.finished:
            break
    assert trial.step is Step.DONE
    assert trial.summary.settled is False
    gave_up = next(t for t, step in trial.history if step is Step.WRITE_SUMMARY)
    assert gave_up - 1000.0 == pytest.approx(5.0, abs=0.01)
    assert trial.summary.imu_samples == 2501  # 0 .. 5.0 s inclusive, at 500 Hz


def test_a_lagging_subscriber_still_gets_the_whole_trial():
    # The samples arrive 8 s late (a loaded machine): the timeout runs on their stamps.
    trial, _, clock = run_to_release()
    clock.now += 8.0
    trial.on_tick()
    assert trial.step is Step.WAIT_REST
    feed_profile(trial, clock)
    assert trial.step is Step.DONE and trial.summary.settled is True
    assert trial.summary.rotation_deg == pytest.approx(40.0, abs=0.1)


def test_no_imu_after_the_release_fails_the_wait():
    trial, actions, clock = run_to_release()
    clock.now += 14.9
    trial.on_tick()
    assert trial.step is Step.WAIT_REST
    clock.now += 0.1
    trial.on_tick()
    assert trial.failed_step is Step.WAIT_REST and 'no IMU sample' in trial.failure
    assert actions.calls[-3:] == ['disarm', 'write_metadata', 'stop_bag']


def test_calibration_retried_while_moving_then_succeeds():
    actions = FakeActions({'calibrate': [(False, 'moving'), (False, 'moving'), (True, 'b')]})
    trial, _, clock = run_to_release(actions)
    assert trial.step is Step.CALIBRATE and actions.calls.count('calibrate') == 1
    for _ in range(2):
        clock.now += 0.6
        trial.on_tick()
    assert actions.calls.count('calibrate') == 3
    assert trial.step is Step.WAIT_REST


def test_calibration_gives_up_after_max_attempts_and_pump_is_off():
    actions = FakeActions({'calibrate': [(False, 'moving')] * 10})
    trial, _, clock = run_to_release(actions, config=TrialConfig(calibrate_max_attempts=3))
    for _ in range(10):
        clock.now += 0.6
        trial.on_tick()
    assert trial.step is Step.FAILED and trial.failed_step is Step.CALIBRATE
    assert 'after 3 attempts' in trial.failure
    assert actions.calls.count('calibrate') == 3
    assert actions.calls[-1] == 'disarm'  # no bag was opened: nothing else to close
    assert trial.summary.outcome == 'failed' and trial.summary.failed_step == 'calibrate_gyro'


@pytest.mark.parametrize('failing', ['check_boards', 'arm', 'start_bag', 'release'])
def test_each_failing_step_is_named_and_cleanup_runs(failing):
    actions = FakeActions({failing: [(False, f'{failing} broke')]})
    trial, _, _ = run_to_release(actions)
    assert trial.step is Step.FAILED
    assert trial.failed_step.value in (failing, 'arm_controller')
    assert trial.failure == f'{failing} broke'
    assert 'disarm' in actions.calls
    bag_requested = 'start_bag' in actions.calls
    assert ('stop_bag' in actions.calls) == bag_requested
    if bag_requested:
        assert actions.calls[-3:] == ['disarm', 'write_metadata', 'stop_bag']
        assert actions.metadata[-1]['outcome'] == 'failed'


def test_a_step_that_never_answers_times_out_and_late_answers_are_ignored():
    actions = FakeActions({'release': 'hang'})
    trial, _, clock = run_to_release(actions)
    assert trial.step is Step.RELEASE
    clock.now += 5.1
    trial.on_tick()
    assert trial.failed_step is Step.RELEASE and 'no answer within 5.0 s' in trial.failure
    assert trial.step is Step.FAILED
    calls = list(actions.calls)
    actions.pending['release'](True, json.dumps({'stamp_ns': 1}))  # too late
    assert trial.step is Step.FAILED and actions.calls == calls


def test_disarm_failure_still_closes_the_bag_and_fails_the_trial():
    actions = FakeActions({'disarm': [(False, 'controller gone')]})
    trial, _, clock = run_to_release(actions)
    feed_profile(trial, clock)
    assert trial.step is Step.FAILED and trial.failed_step is Step.DISARM
    assert actions.calls[-2:] == ['disarm', 'stop_bag']
    assert 'pump may still be on' in trial.summary.cleanup_errors[0]


def test_cleanup_errors_do_not_hide_the_first_failure():
    actions = FakeActions({'release': [(False, 'interlock: IMU silent')],
                           'disarm': [(False, 'no controller')],
                           'stop_bag': [(False, 'no recorder')]})
    trial, _, _ = run_to_release(actions)
    assert trial.failed_step is Step.RELEASE and trial.failure == 'interlock: IMU silent'
    assert trial.summary.cleanup_errors == ['disarm: no controller', 'stop_bag: no recorder']


def test_malformed_release_reply_fails_the_release_step():
    actions = FakeActions({'release': [(True, 'released')]})
    trial, _, _ = run_to_release(actions)
    assert trial.failed_step is Step.RELEASE and 'JSON' in trial.failure


def test_onboard_prefers_the_device_trigger():
    trial, _, clock = run_to_release(condition=TrialCondition(placement='onboard'))
    trial.on_device_trigger({'seq': 70, 't_us': 1, 'stamp_ns': RELEASE_NS + 148_000_000})
    trial.on_trigger({'source': 'controller', 't0_s': 0.15, 'stamp_ns': RELEASE_NS + 15 * 10**7})
    trial.on_trigger({'source': 'device', 't0_s': 0.148, 'agrees': True,
                      'stamp_ns': RELEASE_NS + 148_000_000})
    feed_profile(trial, clock)
    assert trial.summary.t0_s == 0.148 and trial.summary.trigger_agrees is True


def test_onboard_falls_back_to_the_bridge_record_and_ignores_an_earlier_trial():
    trial, _, clock = run_to_release(condition=TrialCondition(placement='onboard'))
    trial.on_device_trigger({'seq': 5, 't_us': 1, 'stamp_ns': RELEASE_NS - 10**9})  # latched
    trial.on_device_trigger({'seq': 70, 't_us': 2, 'stamp_ns': RELEASE_NS + 146_000_000})
    feed_profile(trial, clock)
    s = trial.summary
    assert s.trigger_source == 'device' and s.trigger_agrees is None
    assert s.t0_s == pytest.approx(0.146)


def test_no_trigger_in_a_passive_trial():
    trial, _, clock = run_to_release(condition=TrialCondition(mode='off'))
    feed_profile(trial, clock)
    assert trial.summary.t0_s is None and trial.summary.trigger_source is None


def test_cannot_start_twice():
    trial, _, _ = run_to_release()
    with pytest.raises(TrialStateError):
        trial.start()


@pytest.mark.parametrize('kwargs', [
    {'mode': 'sometimes'}, {'placement': 'cloud'}, {'omega_start_dps': float('nan')},
    {'omega_start_dps': -3.0}, {'ballast_units': 7}, {'side_wall': 'yes'}])
def test_bad_conditions_rejected_with_the_value(kwargs):
    # The condition itself refuses what no trial can be; the rig's check what it cannot
    # carry (7 ballast units: the model goes to 10, the rig to 3).
    with pytest.raises((ConditionError, TrialConfigError),
                       match=repr(next(iter(kwargs.values())))[:6]):
        check_rig_limits(TrialCondition(**kwargs).validate())
    with pytest.raises(TrialConfigError, match=repr(next(iter(kwargs.values())))[:6]):
        lab_condition(**kwargs)


def test_the_trial_refuses_more_ballast_than_the_rig_carries():
    condition = TrialCondition(ballast_units=4)  # a valid simulated condition
    with pytest.raises(TrialConfigError, match='ballast_units must be 0..3'):
        Trial(condition, FakeActions(), lambda: 0.0)


@pytest.mark.parametrize('kwargs', [
    {'settle_time_s': 0.0}, {'timeout_s': float('inf')}, {'min_wait_s': 10.0},
    {'calibrate_max_attempts': 0}])
def test_bad_trial_config_rejected(kwargs):
    with pytest.raises(TrialConfigError):
        TrialConfig(**kwargs).validate()


def test_condition_labels():
    assert TrialCondition().label() == 'b2-threshold-70-offboard'
    assert TrialCondition(ballast_units=1, mode='off', side_wall=True).label() == 'b1-off-wall'


def test_a_controller_fault_while_armed_makes_the_trial_invalid_with_which_and_when():
    trial, actions, clock = run_to_release()
    # A latched fault of an earlier trial came before this arm: not this trial's.
    assert trial.step is Step.WAIT_REST
    trial.on_controller_fault('imu_silence', RELEASE_NS + 250_000_000, 'no IMU for 0.5 s')
    trial.on_controller_fault('imu_silence', RELEASE_NS + 260_000_000)  # republished: once
    feed_profile(trial, clock)
    assert trial.step is Step.DONE and trial.outcome == 'invalid'
    s = trial.summary
    assert s.outcome == 'invalid' and s.failed_step is None
    assert s.invalid_reasons == [
        'controller fault imu_silence at t = 0.250 s (step wait_at_rest): no IMU for 0.5 s']
    assert s.controller_faults == [{'fault': 'imu_silence', 'stamp_ns': RELEASE_NS + 250_000_000,
                                    't_s': pytest.approx(0.25)}]
    assert 'INVALID: controller fault imu_silence' in s.text()
    # The summary in the bag says so too (it was written after the fault).
    assert actions.metadata[1]['outcome'] == 'invalid'


def test_a_fault_outside_the_armed_steps_is_ignored():
    clock = FakeClock()
    trial = Trial(TrialCondition(), FakeActions(answers={'calibrate': 'hang'}), clock,
                  trial_id='t1')
    trial.start()
    assert trial.step is Step.CALIBRATE
    trial.on_controller_fault('imu_silence', 5)  # a latched record from the last trial
    assert trial.controller_faults == [] and trial.invalid_reasons == []


def test_an_incomplete_bag_found_at_the_close_makes_the_trial_invalid():
    class Actions(FakeActions):
        def stop_bag(self, done):
            trial.on_bag_incomplete('the recorder dropped 3 message(s) while the bag was open')
            super().stop_bag(done)

    trial, actions, clock = run_to_release(Actions())
    feed_profile(trial, clock)
    assert trial.step is Step.DONE
    assert trial.summary.outcome == 'invalid'
    assert trial.summary.invalid_reasons == [
        'the recorder dropped 3 message(s) while the bag was open']


def test_the_imu_silence_rule_against_the_bridge():
    from sgi_release.trial import silence_rule_problem

    assert silence_rule_problem(0.5, 0.3, 0.01) is None
    problem = silence_rule_problem(0.1, 0.3, 0.01)
    assert problem.startswith('controller imu_silence_timeout_s=0.1 s must exceed')
    assert silence_rule_problem(0.31, 0.3, 0.01) is not None   # equal is not enough
    assert 'cannot check' in silence_rule_problem(None, 0.3, 0.01)


def test_mode_on_starts_the_bag_arms_and_inflates_a_fixed_time_before_the_release():
    """The paper's ON: the bladder inflates for on_inflate_s of IMU stamps after the board
    reports the pump on, then the release; the summary says when the pump came on."""
    condition = TrialCondition(mode='on')
    trial, actions, clock = run_to_release(condition=condition,
                                           config=TrialConfig(on_inflate_s=0.25))
    assert trial.step is Step.INFLATE
    assert actions.calls == ['check_boards', 'calibrate', 'start_bag', 'write_metadata', 'arm']
    t_on = 999.0
    trial.on_pump_duty(0.0, t_on - 0.1)  # an off report does not start the inflation
    assert trial.pump_on_at_s is None
    trial.on_pump_duty(1.0, t_on)
    trial.on_pump_duty(1.0, t_on + 0.05)  # later reports do not move the pump-on instant
    for k in range(124):  # samples up to 0.248 s after the pump came on: still inflating
        trial.on_imu(t_on + 0.002 * k, 0.0)
    assert trial.step is Step.INFLATE and 'release' not in actions.calls
    trial.on_imu(t_on + 0.25, 0.0)
    assert 'release' in actions.calls and trial.step is Step.WAIT_REST
    feed_profile(trial, clock)
    assert trial.step is Step.DONE, (trial.failed_step, trial.failure)
    assert trial.summary.pump_on_s == pytest.approx(t_on - RELEASE_NS * 1e-9)


def test_mode_on_fails_when_the_board_never_reports_the_pump_on():
    trial, actions, clock = run_to_release(condition=TrialCondition(mode='on'))
    assert trial.step is Step.INFLATE
    clock.now += trial.config.step_timeout_s + trial.config.on_inflate_s + 0.01
    trial.on_tick()
    assert trial.failed_step is Step.INFLATE
    assert 'did not report the pump on' in trial.failure
    assert 'release' not in actions.calls and 'disarm' in actions.calls
