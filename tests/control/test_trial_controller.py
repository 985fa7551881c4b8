"""The threshold rule as a simulated trial's pump controller (no DEM, no ROS).

``threshold_controller(condition)`` must decide as the rule does on the same samples: off
until the first |omega_z| >= omega_start, then the condition's duty; on from the release in
mode on; never on in mode off; the rule's own periodic checks (max inflation) apply.
"""

from __future__ import annotations

import math

from sgi_common.condition import TrialCondition
from sgi_common.control.trial_controller import RuleController, threshold_controller

DT = 0.002  # s, 500 Hz


def _duties(ctl: RuleController, omegas_dps, t_release: float = 1.0) -> list[float]:
    out = [ctl.start(t_release)]
    for k, w in enumerate(omegas_dps, start=1):
        out.append(ctl.sample(t_release + k * DT, math.radians(w)))
    return out


def test_threshold_mode_turns_on_at_the_first_sample_at_the_threshold():
    cond = TrialCondition(ballast_units=2, mode='threshold', omega_start_dps=70.0, duty=0.6)
    ctl = threshold_controller(cond)
    duties = _duties(ctl, [0.0, 30.0, -69.9, -70.0, 10.0, 0.0])
    assert duties == [0.0, 0.0, 0.0, 0.0, 0.6, 0.6, 0.6]   # latched, the condition's duty
    trigger = ctl.rule.trigger
    assert trigger is not None and trigger.seq == 4
    assert trigger.t0_s == (1.0 + 4 * DT) - 1.0
    ctl.stop(1.0 + 7 * DT)
    assert not ctl.rule.armed and ctl.rule.pump_duty == 0.0


def test_on_mode_pumps_from_the_release_and_off_mode_never():
    assert _duties(threshold_controller(TrialCondition(mode='on')), [0.0, 0.0]) == [1.0] * 3
    passive = threshold_controller(TrialCondition(mode='off'))
    assert _duties(passive, [500.0, -500.0, 900.0]) == [0.0] * 4


def test_the_rules_max_inflation_applies_at_each_sample():
    ctl = threshold_controller(TrialCondition(mode='on'))
    limit = ctl.rule.config.max_inflation_s
    assert ctl.start(0.0) == 1.0
    assert ctl.sample(0.5 * limit, 0.0) == 1.0
    assert ctl.sample(limit + DT, 0.0) == 0.0       # spent: off until the next trial
    assert ctl.sample(limit + 2 * DT, math.radians(300.0)) == 0.0
    # after stop, a new start re-arms the rule
    ctl.stop(limit + 3 * DT)
    assert ctl.start(10.0) == 1.0
