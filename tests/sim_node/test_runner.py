"""The sim runner without ROS: the lockstep protocol, the inbox, pacing, releases, calibration.

A scripted plant and a hand-moved wall clock; the outputs are recorded in order. Stamps are
integer ns of sim time, so they are compared exactly.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from sgi_release.interlocks import InterlockConfig, ReleaseInterlocks
from sgi_sim.imu_model import ImuModel, ImuModelConfig
from sgi_sim.plant import HoldAfter, ScriptedPlant
from sgi_sim.runner import STATUS_PERIOD_NS, TURN_POLL_S, RunnerSettings, SimRunner
from sgi_sim.sim_clock import ActuationQueue, LockstepGate, PlantStepper, SampleClock
from sgi_sim.virtual_boards import VirtualIntruderBoard, VirtualReleaseBoard

START_NS = 1_000_000_000
PERIOD_NS = 2_000_000  # 500 Hz
DELAY_S = 0.004


class Recorder:
    """SimOutputs that keeps every call, in order."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def of(self, kind: str) -> list[tuple]:
        return [c[1:] for c in self.calls if c[0] == kind]

    def clock(self, stamp_ns):
        self.calls.append(('clock', stamp_ns))

    def imu(self, stamp_ns, counts, device_us, source):
        self.calls.append(('imu', stamp_ns, tuple(counts), device_us, source))

    def triggered(self, record):
        self.calls.append(('triggered', record))

    def pump_duty(self, duty):
        self.calls.append(('pump_duty', duty))

    def gyro_bias(self, record):
        self.calls.append(('gyro_bias', record))

    def battery(self, stamp_ns, voltage_v):
        self.calls.append(('battery', stamp_ns, voltage_v))

    def release(self, stamp_ns, t_us, source):
        self.calls.append(('release', stamp_ns, t_us, source))

    def truth(self, result, stamp_ns):
        self.calls.append(('truth', stamp_ns, result.state))


class WallClock:
    def __init__(self) -> None:
        self.s = 100.0

    def __call__(self) -> float:
        return self.s


def make_runner(*, lockstep=True, ack_publishers=1, settings=None, seed=3, interlocks=None,
                timeout_s=2.0):
    rng = np.random.default_rng(seed)
    imu = ImuModel(ImuModelConfig(), rng)
    stepper = PlantStepper(HoldAfter(ScriptedPlant(), 0.6), SampleClock(500, START_NS),
                           ActuationQueue(DELAY_S))
    board = VirtualIntruderBoard(rng, imu.mpu.gyro_lsb_per_dps)
    wall = WallClock()
    publishers = {'n': ack_publishers}
    outputs = Recorder()
    runner = SimRunner(
        stepper, imu, board, VirtualReleaseBoard(rng),
        interlocks or ReleaseInterlocks(InterlockConfig()),
        LockstepGate(lockstep, timeout_s), outputs, settings or RunnerSettings(),
        ack_publishers=lambda: publishers['n'], monotonic=wall)
    return runner, outputs, wall, publishers


def test_lockstep_each_sample_waits_for_the_ack_of_the_last():
    runner, out, wall, _ = make_runner()
    assert runner.step()  # nothing published yet: the first sample goes at once
    first = START_NS + PERIOD_NS
    assert out.of('clock') == [(first,)] and runner.now_ns == first
    # Waiting for the ack of the first sample: no sample, however often it is asked.
    for _ in range(3):
        assert not runner.step()
    assert runner.turn() == TURN_POLL_S
    runner.ack(first - PERIOD_NS)  # an older stamp is not this sample's ack
    assert not runner.step()
    runner.ack(first)
    assert runner.step() and runner.now_ns == first + PERIOD_NS
    assert runner.gate.acks_received == 2 and runner.gate.acks_missed == 0
    assert runner.counts['samples'] == 2


def test_lockstep_order_of_outputs_for_one_sample():
    runner, out, _, _ = make_runner()
    runner.step()
    kinds = [c[0] for c in out.calls]
    # The first sample also carries the first battery status (then every 0.1 s of sim time).
    assert kinds == ['clock', 'imu', 'battery', 'pump_duty', 'truth']
    stamp, counts, device_us, source = out.of('imu')[0]
    assert stamp == START_NS + PERIOD_NS and device_us == PERIOD_NS // 1000
    assert source == f'{runner.board.boot_id}:0' and len(counts) == 6


def test_a_command_sent_before_the_ack_acts_delay_after_that_sample():
    runner, out, _, _ = make_runner(settings=RunnerSettings(release_at_s=1.01))
    for _ in range(10):
        runner.step()
        runner.ack(runner.now_ns)
    assert out.of('release') == [(1_010_000_000 + round(DELAY_S * 1e9),
                                  (1_010_000_000 + round(DELAY_S * 1e9)) // 1000,
                                  f'sgi-sim-release/{runner.release_board.boot_id}')]
    stamp = runner.now_ns
    runner.pump(1.0)  # arrives while the sim waits for the ack of ``stamp``
    runner.ack(stamp)
    applied = []
    for _ in range(3):
        runner.step()
        runner.ack(runner.now_ns)
        applied.append(runner.stepper.last_state.pump_duty)
    assert ('pump_duty', 1.0) in out.calls  # the board's answer, published at once
    # Received at ``stamp`` (the last sample), effective 4 ms later: after two 2 ms periods.
    assert applied == [0.0, 1.0, 1.0]
    assert runner.counts['pump_commands'] == 1 and runner.counts['pump_refused'] == 0


def test_lockstep_timeout_advances_anyway_and_counts_it():
    runner, _, wall, _ = make_runner(timeout_s=0.5)
    runner.step()
    wall.s += 0.4
    assert not runner.step()
    wall.s += 0.1
    assert runner.step() and runner.gate.acks_missed == 1
    level, message = runner.health()
    assert level == 1 and message == 'lockstep acks missed'


def test_no_ack_publisher_free_runs_paced_by_the_real_time_factor():
    runner, _, wall, publishers = make_runner(ack_publishers=0,
                                              settings=RunnerSettings(real_time_factor=0.5))
    # Sample k is due 2 ms * k / 0.5 wall time after the first step.
    assert not runner.step()  # the first turn anchors wall time: the first sample is 4 ms out
    wall.s += 0.0039
    assert not runner.step()
    assert runner.turn() == pytest.approx(0.0001, abs=1e-9)
    wall.s += 0.0001
    assert runner.step() and runner.gate.free_run_samples == 1
    # An acker appears: lockstep from now on (the last sample still waits for its ack).
    publishers['n'] = 1
    wall.s += 1.0
    assert not runner.step()
    runner.ack(runner.now_ns)
    assert runner.step() and runner.gate.free_run_samples == 1


def test_waiting_for_the_acker_takes_no_sample_without_one():
    runner, out, wall, publishers = make_runner(
        ack_publishers=0, settings=RunnerSettings(wait_for_acker=True))
    wall.s += 10.0
    assert not runner.step() and not out.calls
    publishers['n'] = 1
    assert runner.step()


def test_as_fast_as_possible_and_free_time_mode():
    runner, _, _, _ = make_runner(lockstep=False, settings=RunnerSettings(real_time_factor=0))
    assert all(runner.step() for _ in range(5))
    assert runner.gate.free_run_samples == 0  # not counted: free mode is not a lockstep escape
    runner.set_settings(real_time_factor=1.0)
    assert runner.settings.real_time_factor == 1.0


def test_release_request_goes_through_the_interlocks():
    runner, out, _, _ = make_runner()
    refused = runner.request_release(wait_s=0.1)
    assert not refused.success and 'magnet not holding' in refused.message
    assert runner.hold().success
    refused = runner.request_release(wait_s=0.1)
    assert not refused.success and 'gyro not calibrated' in refused.message
    assert runner.release_board.magnet_on  # a refusal leaves the magnet holding
    runner.interlocks.config = InterlockConfig(
        require_gyro_calibration=False, require_recording=False)
    runner.step()
    runner.ack(runner.now_ns)
    answers = []
    caller = threading.Thread(target=lambda: answers.append(runner.request_release(5.0)))
    caller.start()
    while caller.is_alive():
        runner.step()
        runner.ack(runner.now_ns)
        caller.join(0.01)
    answer = answers[0]
    assert answer.success, answer.message
    record = json.loads(answer.message)
    assert record['stamp_ns'] == out.of('release')[0][0] == runner.released_at_ns
    assert record['boot_id'] == runner.release_board.boot_id
    again = runner.request_release(wait_s=0.1)
    assert not again.success and 'trial already running' in again.message
    assert runner.end_trial().message == 'trial ended'
    assert runner.end_trial().message == 'no trial was running'
    assert runner.hold().success and runner.release_board.magnet_on


def test_calibration_answers_with_the_bias_and_publishes_it():
    runner, out, _, _ = make_runner()
    answers = []
    caller = threading.Thread(target=lambda: answers.append(runner.calibrate(16, 5.0)))
    caller.start()
    while caller.is_alive():
        runner.step()
        runner.ack(runner.now_ns)
        caller.join(0.001)
    assert answers[0].success, answers[0].message
    bias = json.loads(answers[0].message)['gyro_bias_counts']
    (record,), = out.of('gyro_bias')
    assert record['bias_counts'] == bias and record['boot_id'] == runner.board.boot_id
    # Out of 16..2048: the board refuses when the runner hands the request over.
    answers.clear()
    caller = threading.Thread(target=lambda: answers.append(runner.calibrate(3, 5.0)))
    caller.start()
    while caller.is_alive():
        runner.step()
        runner.ack(runner.now_ns)
        caller.join(0.001)
    assert not answers[0].success and 'calibration samples=3' in answers[0].message


def test_calibration_without_samples_times_out():
    runner, _, _, _ = make_runner()
    answer = runner.calibrate(16, 0.01)
    assert not answer.success and 'did not arrive' in answer.message


def test_autonomous_disarm_clears_the_trigger_and_a_refused_pump_is_counted():
    warnings = []
    runner, out, _, _ = make_runner()
    runner._warn = warnings.append
    runner.autonomous(True, 70.0, 1.0, True)
    runner.step()
    runner.pump(0.5)  # refused while autonomous (the firmware's 409)
    runner.pump(0.6)
    runner.ack(runner.now_ns)
    runner.step()
    assert runner.counts['pump_refused'] == 2 and len(warnings) == 1
    assert runner.health()[0] == 1
    runner.autonomous(False, 70.0, 1.0, True)
    runner.ack(runner.now_ns)
    runner.step()
    assert out.of('triggered') == [(None,)]


def test_status_every_tenth_of_a_sim_second_and_truth_decimation():
    runner, out, _, _ = make_runner(settings=RunnerSettings(truth_decimation=5))
    for _ in range(100):
        runner.step()
        runner.ack(runner.now_ns)
    stamps = [s for s, _ in out.of('battery')]
    assert stamps == [START_NS + PERIOD_NS, START_NS + PERIOD_NS + STATUS_PERIOD_NS]
    assert [s for s, _ in out.of('truth')] == [START_NS + k * PERIOD_NS
                                               for k in range(5, 101, 5)]


def test_same_seed_same_outputs_bit_for_bit():
    def run(seed):
        runner, out, _, _ = make_runner(seed=seed, settings=RunnerSettings(release_at_s=1.01))
        for k in range(150):
            runner.step()
            if k == 60:
                runner.pump(1.0)
            runner.ack(runner.now_ns)
        return out.calls

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_run_until_stopped_in_a_thread():
    runner, out, _, _ = make_runner(lockstep=False, settings=RunnerSettings(real_time_factor=0))
    stop = threading.Event()
    worker = threading.Thread(target=runner.run, args=(stop,))
    worker.start()
    while runner.counts['samples'] < 20:
        worker.join(0.001)
    stop.set()
    runner.wake()
    worker.join(5.0)
    assert not worker.is_alive() and len(out.of('clock')) == runner.counts['samples']


def test_an_ack_that_overtakes_its_command_holds_the_next_sample_until_the_command():
    runner, _, _, _ = make_runner()
    runner.step()
    stamp = runner.now_ns
    runner.ack(stamp, pump_commands=1)
    assert not runner.step() and runner.now_ns == stamp
    runner.pump(1.0)
    assert runner.step() and runner.counts['pump_commands'] == 1


def test_an_external_waiter_is_called_outside_the_lock_and_woken_by_posts():
    """The node's waiter takes acks on the worker thread: the runner calls it without its lock
    (the waiter delivers into the runner), and a post from another thread wakes it."""
    woken = []
    calls = []

    def waiter(timeout_s: float) -> None:
        calls.append(timeout_s)
        runner.ack(runner.now_ns)  # would deadlock if the lock were held

    runner, _, _, _ = make_runner()
    runner._waiter, runner._wake_hook = waiter, lambda: woken.append(True)
    assert runner.step()
    assert not runner.step(block=True) and calls == [TURN_POLL_S]
    assert runner.step()
    woken.clear()
    runner.autonomous(True, 70.0, 1.0, True)
    assert woken


def test_a_poll_delivers_commands_to_a_free_running_sim_that_never_waits():
    runner, _, _, _ = make_runner(lockstep=False, settings=RunnerSettings(real_time_factor=0))
    delivered = []

    def poll() -> None:
        if not delivered:
            delivered.append(True)
            runner.pump(1.0)

    runner._poll = poll
    assert runner.step() and runner.counts['pump_commands'] == 1
