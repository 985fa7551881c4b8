"""The bladder's growth law: sphere-equivalent volume fed by the pump, radius from the volume.

The paper: a grain of initial radius 0.1 mm grows at 14.3676 cm^3/s while the pump runs, to
about 1.4 cm diameter in about 0.1 s (4/3 pi (7 mm)^3 / 14.3676 cm^3/s = 0.1000 s). The pump
duty scales the rate. After the pump stops the bladder holds its volume or deflates at a
configured rate (``BladderConfig.after_pump``). The radius handed to the engine lags the
analytic one by at most ``max_dr_per_update_m`` per update, so the first instants (where
dr/dt of r ~ t^(1/3) is unbounded) cannot create a large overlap with a grain.
"""

from __future__ import annotations

import math

from sgi_dem.errors import TrialError
from sgi_dem.scene import BladderConfig


def sphere_volume(radius_m: float) -> float:
    return 4.0 / 3.0 * math.pi * radius_m ** 3


def sphere_radius(volume_m3: float) -> float:
    return (3.0 * max(volume_m3, 0.0) / (4.0 * math.pi)) ** (1.0 / 3.0)


def analytic_radius(t_pump_s: float, config: BladderConfig, duty: float = 1.0) -> float:
    """Radius (m) after pumping t_pump_s at constant duty from the initial radius (no cap)."""
    vol = sphere_volume(config.radius_initial_m) + duty * config.volume_rate_m3_s * t_pump_s
    return min(sphere_radius(vol), config.radius_max_m)


class BladderModel:
    """Integrates the pumped volume and the (rate-capped) radius applied to the engine."""

    def __init__(self, config: BladderConfig) -> None:
        config.validate()
        self.config = config
        self.volume_m3 = sphere_volume(config.radius_initial_m)
        self.applied_radius_m = config.radius_initial_m
        self.duty = 0.0
        self.pumped_time_s = 0.0

    @property
    def target_radius_m(self) -> float:
        """Radius of the sphere-equivalent volume (m), before the per-update cap."""
        return min(sphere_radius(self.volume_m3), self.config.radius_max_m)

    def set_duty(self, duty: float) -> None:
        if not math.isfinite(duty) or not 0.0 <= duty <= 1.0:
            raise TrialError(f'pump duty {duty!r} outside [0, 1]')
        self.duty = float(duty)

    def advance(self, dt_s: float) -> float:
        """Advance the volume by dt_s at the current duty; return the radius to apply (m)."""
        cfg = self.config
        v_min = sphere_volume(cfg.radius_initial_m)
        v_max = sphere_volume(cfg.radius_max_m)
        if self.duty > 0.0:
            self.volume_m3 = min(v_max, self.volume_m3 + self.duty * cfg.volume_rate_m3_s * dt_s)
            self.pumped_time_s += dt_s
        elif cfg.after_pump == 'deflate':
            self.volume_m3 = max(v_min, self.volume_m3 - cfg.deflate_rate_m3_s * dt_s)
        target = self.target_radius_m
        step = cfg.max_dr_per_update_m
        if target > self.applied_radius_m:
            self.applied_radius_m = min(target, self.applied_radius_m + step)
        else:
            self.applied_radius_m = max(target, self.applied_radius_m - step)
        return self.applied_radius_m

    @property
    def settled(self) -> bool:
        """True when the applied radius equals the target (no catching up pending)."""
        return abs(self.applied_radius_m - self.target_radius_m) < 1e-12
