"""Unit tests of the pure threshold rule (no ROS): config validation, state machine, reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sgi_common.control.config import ControllerConfig, onboard_limitations
from sgi_common.control.errors import ConfigError, RuleStateError
from sgi_common.control.rule import ThresholdRule, first_trigger_index

DT = 0.002  # s, 500 Hz like the firmware's default rate


def rad(dps: float) -> float:
    return math.radians(dps)


def feed(rule: ThresholdRule, omegas_dps, start_s: float = 0.0):
    """Feed samples at 500 Hz from ``start_s``; return the decisions."""
    return [rule.on_sample(start_s + i * DT, rad(w), seq=i) for i, w in enumerate(omegas_dps)]


# ---- ControllerConfig.validate ------------------------------------------------------------
def test_defaults_are_the_papers_rule():
    config = ControllerConfig().validate()
    assert (config.mode, config.omega_start_dps, config.duty, config.latch) == (
        'threshold', 70.0, 1.0, True)
    assert config.debounce_samples == 1


@pytest.mark.parametrize('field, value', [
    ('mode', 'sometimes'), ('mode', ''), ('omega_start_dps', 0.0),
    ('omega_start_dps', -70.0), ('omega_start_dps', 2000.0), ('omega_start_dps', math.nan),
    ('omega_start_dps', math.inf), ('omega_start_dps', 'fast'), ('duty', 0.0), ('duty', 1.01),
    ('duty', math.nan), ('latch', 1), ('hysteresis_dps', -1.0), ('hysteresis_dps', 70.0),
    ('hysteresis_dps', math.nan), ('debounce_samples', 0), ('debounce_samples', 2.0),
    ('debounce_samples', True), ('max_inflation_s', 0.0), ('max_inflation_s', -1.0),
    ('max_inflation_s', math.nan), ('imu_silence_timeout_s', 0.0),
    ('imu_silence_timeout_s', math.inf),
])
def test_validate_rejects_bad_value_naming_it(field, value):
    with pytest.raises(ConfigError) as info:
        ControllerConfig(**{field: value}).validate()
    assert info.value.field == field
    assert repr(value) in str(info.value)


def test_with_changes_validates_and_rejects_unknown_names():
    assert ControllerConfig().with_changes(omega_start_dps=60.0).omega_start_dps == 60.0
    with pytest.raises(ConfigError):
        ControllerConfig().with_changes(threshold=3)
    with pytest.raises(ConfigError):
        ControllerConfig().with_changes(duty=-0.5)


def test_onboard_limitations_name_what_the_firmware_cannot_do():
    assert onboard_limitations(ControllerConfig()) is None
    assert 'debounce' in onboard_limitations(ControllerConfig(debounce_samples=3))
    unlatched = ControllerConfig(latch=False, hysteresis_dps=5.0)
    assert 'hysteresis' in onboard_limitations(unlatched)
    assert onboard_limitations(ControllerConfig(latch=False)) is None


# ---- the state machine ---------------------------------------------------------------------
def test_pump_turns_on_at_first_sample_at_or_above_threshold():
    rule = ThresholdRule(ControllerConfig())
    rule.arm(release_time_s=10.0, now_s=10.0)
    omegas = [0, 20, 40, 69.999, 70.0, 90, 30]
    decisions = feed(rule, omegas, start_s=10.0)
    duties = [d.pump_duty for d in decisions]
    assert duties == [0, 0, 0, 0, 1.0, 1.0, 1.0]  # latched: stays on below threshold
    assert [d.changed for d in decisions] == [False] * 4 + [True, False, False]
    trigger = decisions[4].trigger
    assert trigger is not None and trigger.seq == 4
    assert trigger.t0_s == pytest.approx(4 * DT)
    assert trigger.stamp_s == pytest.approx(10.0 + 4 * DT)
    assert trigger.omega_dps == pytest.approx(70.0)
    assert trigger.omega_rad_s == pytest.approx(rad(70.0))
    assert all(d.trigger is None for i, d in enumerate(decisions) if i != 4)


def test_negative_rotation_triggers_on_magnitude():
    rule = ThresholdRule(ControllerConfig(duty=0.6))
    rule.arm(0.0)
    decisions = feed(rule, [-10, -71, -80])
    assert [d.pump_duty for d in decisions] == [0, 0.6, 0.6]
    assert decisions[1].trigger.omega_dps == pytest.approx(-71)


def test_not_armed_does_nothing_and_disarm_turns_pump_off():
    rule = ThresholdRule(ControllerConfig())
    assert not rule.on_sample(0.0, rad(100)).accepted
    assert rule.pump_duty == 0.0
    rule.arm(0.0)
    assert feed(rule, [100])[0].pump_duty == 1.0
    off = rule.disarm(0.01)
    assert off.changed and off.pump_duty == 0.0 and off.reason == 'disarm'
    assert not rule.on_sample(0.02, rad(100)).accepted
    assert rule.disarm().changed is False


def test_arm_twice_and_reconfigure_while_armed_are_refused():
    rule = ThresholdRule(ControllerConfig())
    rule.arm(0.0)
    with pytest.raises(RuleStateError):
        rule.arm(0.0)
    with pytest.raises(RuleStateError):
        rule.reconfigure(ControllerConfig(omega_start_dps=50))
    rule.disarm()
    rule.reconfigure(ControllerConfig(omega_start_dps=50))
    rule.arm(0.0)
    assert feed(rule, [55])[0].pump_duty == 1.0


def test_rearm_starts_a_fresh_trial():
    rule = ThresholdRule(ControllerConfig())
    rule.arm(0.0)
    feed(rule, [100])
    rule.disarm(0.01)
    rule.arm(5.0)
    assert rule.trigger is None and rule.pump_duty == 0.0
    decisions = feed(rule, [10, 80], start_s=5.0)
    assert decisions[1].trigger.t0_s == pytest.approx(DT)


def test_mode_off_never_and_mode_on_at_arm():
    off = ThresholdRule(ControllerConfig(mode='off'))
    off.arm(0.0)
    assert all(d.pump_duty == 0.0 for d in feed(off, [0, 500, 1000]))
    on = ThresholdRule(ControllerConfig(mode='on', duty=0.8))
    armed = on.arm(0.0, now_s=-1.0)
    assert armed.changed and armed.pump_duty == 0.8 and armed.reason == 'armed_on'
    assert all(d.pump_duty == 0.8 and d.trigger is None for d in feed(on, [0, 100]))
    assert on.trigger is None


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_samples_are_rejected_counted_and_do_not_break_a_debounce_run(bad):
    rule = ThresholdRule(ControllerConfig(debounce_samples=2))
    rule.arm(0.0)
    first = rule.on_sample(0.000, rad(80))
    rejected = rule.on_sample(0.001, bad)
    rejected_stamp = rule.on_sample(bad, rad(80))
    second = rule.on_sample(0.002, rad(80))
    assert (first.pump_duty, first.accepted) == (0.0, True)
    assert not rejected.accepted and rejected.reason == 'non_finite' and not rejected.changed
    assert not rejected_stamp.accepted
    assert second.pump_duty == 1.0 and second.trigger is not None
    assert rule.rejected_non_finite == 2 and rule.samples_accepted == 2


def test_non_increasing_stamps_are_rejected_and_counted():
    rule = ThresholdRule(ControllerConfig())
    rule.arm(0.0)
    rule.on_sample(1.0, rad(10))
    same = rule.on_sample(1.0, rad(100))
    older = rule.on_sample(0.5, rad(100))
    assert not same.accepted and not older.accepted
    assert same.reason == 'non_increasing_stamp'
    assert rule.pump_duty == 0.0 and rule.rejected_non_increasing == 2
    assert rule.on_sample(1.001, rad(100)).trigger is not None


def test_debounce_needs_n_consecutive_samples():
    rule = ThresholdRule(ControllerConfig(debounce_samples=3))
    rule.arm(0.0)
    decisions = feed(rule, [80, 80, 60, 80, 80, 80, 80])
    assert [d.pump_duty for d in decisions] == [0, 0, 0, 0, 0, 1, 1]
    assert decisions[5].trigger.seq == 5


def test_unlatched_turns_off_below_threshold_minus_hysteresis_and_on_again():
    rule = ThresholdRule(ControllerConfig(latch=False, hysteresis_dps=10.0))
    rule.arm(0.0)
    decisions = feed(rule, [80, 65, 60.001, 59.9, 65, 70, 10])
    assert [d.pump_duty for d in decisions] == [1, 1, 1, 0, 0, 1, 0]
    assert [d.reason for d in decisions] == [
        'trigger', '', '', 'below_threshold', '', 'reactivated', 'below_threshold']
    assert decisions[0].trigger is not None and decisions[5].trigger is None
    assert rule.trigger.seq == 0


def test_max_inflation_turns_pump_off_for_good():
    rule = ThresholdRule(ControllerConfig(max_inflation_s=0.01, latch=False))
    rule.arm(0.0)
    feed(rule, [80])  # on at t = 0
    assert rule.on_tick(0.005).pump_duty == 1.0
    spent = rule.on_tick(0.011)
    assert spent.changed and spent.pump_duty == 0.0 and spent.reason == 'max_inflation'
    assert rule.inflation_spent
    later = feed(rule, [0, 100, 100], start_s=0.012)
    assert all(d.pump_duty == 0.0 for d in later)


def test_max_inflation_accumulates_over_unlatched_activations():
    rule = ThresholdRule(ControllerConfig(max_inflation_s=0.005, latch=False))
    rule.arm(0.0)
    decisions = feed(rule, [80, 80, 0, 0, 80, 80, 80, 80])  # on 0..0.004, then 0.008..
    # 0.004 s used in the first activation, so the second ends 0.001 s after 0.008
    assert [d.pump_duty for d in decisions] == [1, 1, 0, 0, 1, 0, 0, 0]
    assert decisions[5].reason == 'max_inflation'


def test_max_inflation_applies_to_mode_on_armed_without_clock():
    rule = ThresholdRule(ControllerConfig(mode='on', max_inflation_s=0.5,
                                          imu_silence_timeout_s=1.0))
    rule.arm()
    assert rule.pump_duty == 1.0
    rule.on_tick(100.0)  # first time reference
    assert rule.on_tick(100.4).pump_duty == 1.0
    assert rule.on_tick(100.5).reason == 'max_inflation'


def test_imu_silence_turns_pump_off_and_latches_a_fault():
    rule = ThresholdRule(ControllerConfig(imu_silence_timeout_s=0.1))
    rule.arm(0.0, now_s=0.0)
    feed(rule, [100])
    assert rule.on_tick(0.1).pump_duty == 1.0 and rule.fault is None
    fault = rule.on_tick(0.1001)
    assert fault.changed and fault.pump_duty == 0.0 and fault.reason == 'imu_silence'
    assert rule.fault == 'imu_silence'
    assert all(d.pump_duty == 0.0 for d in feed(rule, [100, 100], start_s=0.2))
    rule.disarm()
    rule.arm(1.0)
    assert rule.fault is None


def test_silence_uses_arrival_time_when_given():
    rule = ThresholdRule(ControllerConfig(imu_silence_timeout_s=0.1))
    rule.arm(0.0, now_s=0.0)
    # Batched samples stamped long ago but received just now keep the rule alive.
    rule.on_sample(0.0, 0.0, received_s=0.5)
    assert rule.on_tick(0.55).reason == '' and rule.fault is None
    assert rule.on_tick(0.61).reason == 'imu_silence'


def test_silence_before_any_sample_counts_from_arm():
    rule = ThresholdRule(ControllerConfig(imu_silence_timeout_s=0.1))
    rule.arm(None, now_s=3.0)
    assert rule.on_tick(3.05).reason == ''
    assert rule.on_tick(3.2).reason == 'imu_silence'


def test_release_time_learned_after_the_trigger_fills_t0():
    rule = ThresholdRule(ControllerConfig())
    rule.arm(None, now_s=0.0)
    trigger = feed(rule, [0, 90], start_s=2.0)[1].trigger
    assert trigger.t0_s is None
    rule.set_release_time(1.9)
    assert rule.trigger.t0_s == pytest.approx(2.0 + DT - 1.9)


# ---- the state machine against a slow, obviously right reference --------------------------
def naive_first_index(omega_rad_s: np.ndarray, threshold_dps: float, n: int) -> int | None:
    """Scan the whole array for the first index ending N consecutive |omega| >= threshold."""
    threshold = math.radians(threshold_dps)
    finite = [i for i in range(len(omega_rad_s)) if math.isfinite(omega_rad_s[i])]
    for k in range(n - 1, len(finite)):
        window = finite[k - n + 1:k + 1]
        if all(abs(omega_rad_s[i]) >= threshold for i in window):
            return finite[k]
    return None


def test_state_machine_matches_naive_reference_on_random_sequences():
    rng = np.random.default_rng(20240333)
    checked_triggers = 0
    for trial in range(400):
        n = int(rng.integers(1, 6))
        threshold = float(rng.uniform(20, 120))
        length = int(rng.integers(1, 200))
        omega = np.radians(rng.normal(0, threshold * rng.uniform(0.3, 1.5), length))
        if trial % 4 == 0:  # exact threshold values and NaNs, the edge cases
            omega[rng.integers(0, length, size=max(1, length // 10))] = math.radians(threshold)
            omega[rng.integers(0, length, size=max(1, length // 20))] = math.nan
        config = ControllerConfig(omega_start_dps=threshold, debounce_samples=n,
                                  max_inflation_s=60.0)
        expected = naive_first_index(omega, threshold, n)
        assert first_trigger_index(omega, config) == expected, (trial, n, threshold)
        checked_triggers += expected is not None
    assert checked_triggers > 100  # the comparison exercised real triggers, not only None


def test_first_trigger_index_modes_and_shapes():
    omega = np.radians([0, 50, 80, 90])
    assert first_trigger_index(omega, ControllerConfig()) == 2
    assert first_trigger_index(omega, ControllerConfig(mode='off')) is None
    assert first_trigger_index(omega, ControllerConfig(mode='on')) is None
    assert first_trigger_index(np.zeros(0), ControllerConfig()) is None
    stamps = np.array([0.0, 0.1, 0.2, 0.3])
    assert first_trigger_index(omega, ControllerConfig(), stamps_s=stamps) == 2
    with pytest.raises(ValueError):
        first_trigger_index(omega, ControllerConfig(), stamps_s=stamps[:2])
    with pytest.raises(ValueError):
        first_trigger_index(np.zeros((2, 2)), ControllerConfig())


def test_shipped_yaml_equals_the_declared_defaults():
    from pathlib import Path

    from sgi_common.control.config import PARAMETERS, config_from_values
    from sgi_common.params import defaults
    import yaml

    path = (Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'sgi_control' / 'config'
            / 'controller_node.yaml')
    shipped = yaml.safe_load(path.read_text())['/**']['ros__parameters']
    assert shipped == defaults(PARAMETERS)
    assert config_from_values(shipped) == ControllerConfig()


def test_yaml_on_off_booleans_mean_the_modes():
    from sgi_common.control.config import config_from_values
    assert config_from_values({'mode': True}).mode == 'on'
    assert config_from_values({'mode': False}).mode == 'off'
    with pytest.raises(ConfigError):
        config_from_values({'mode': 3})
