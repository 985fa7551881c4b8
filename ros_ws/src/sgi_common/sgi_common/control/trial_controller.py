"""The threshold rule as the pump controller of a simulated trial (``sgi_dem.trial``).

The DEM knows nothing of the rule: ``sgi_dem.trial.run_trial`` takes a factory
``condition -> controller`` whose controller has ``start(release_time_s) -> duty``,
``sample(time_s, omega_z_rad_s) -> duty`` and ``stop(time_s)``
(``sgi_dem.trial.PumpController``). :func:`threshold_controller` is that factory for the
lab's rule, so a simulated trial decides exactly as the controller node would on the same
samples. Times in s on the trial's one clock (the engine's), omega_z in rad/s (CCW +), duty
in [0, 1].
"""

from __future__ import annotations

from sgi_common.condition import TrialCondition
from sgi_common.control.config import ControllerConfig
from sgi_common.control.rule import ThresholdRule

__all__ = ['RuleController', 'threshold_controller']


class RuleController:
    """A :class:`ThresholdRule` driven by a simulated trial: one sample at a time."""

    def __init__(self, rule: ThresholdRule) -> None:
        self.rule = rule
        self._seq = 0

    def start(self, release_time_s: float) -> float:
        """Arm at the release instant (s); the pump duty from now on (mode ``on``: on)."""
        self._seq = 0
        self.rule.arm(release_time_s=release_time_s, now_s=release_time_s)
        return self.rule.pump_duty

    def sample(self, time_s: float, omega_z_rad_s: float) -> float:
        """One sample of omega_z (rad/s) at time_s (s), then the periodic check (max
        inflation, silence) at the same instant; the pump duty from now on."""
        self._seq += 1
        self.rule.on_sample(time_s, omega_z_rad_s, seq=self._seq)
        self.rule.on_tick(time_s)
        return self.rule.pump_duty

    def stop(self, time_s: float) -> None:
        """The trial is over (s): disarm, pump off."""
        self.rule.disarm(now_s=time_s)


def threshold_controller(condition: TrialCondition) -> RuleController:
    """The lab's threshold rule configured from the condition's mode, threshold and duty."""
    config = ControllerConfig(mode=condition.mode.value,
                              omega_start_dps=condition.omega_start_dps, duty=condition.duty)
    return RuleController(ThresholdRule(config))
