"""Trials on the ROM, in the DEM trial's shapes so the same plant adapter and analysis apply.

- :class:`RomTrial`: the step-wise plant (``release``, ``set_pump``, ``step``, ``state``)
  with :class:`sgi_dem.trial.SimTrial`'s interface; positions are the disk centre in the
  cell frame (free surface y = 0, released at x = 0, centre at y = R).
- :func:`run_rom_trial`: a whole trial with a pump controller fed at the IMU rate (the lab's
  rule object, exactly as :func:`sgi_dem.trial.run_trial`) -> ``TrialResult``.
- :func:`simulate`: the same trial with the threshold rule inside the kernel (one or two
  kernel calls: the dense sweeps); only the figures, not the series.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time

import numpy as np
from sgi_common.condition import Mode, TrialCondition

from sgi_dem.errors import TrialError
from sgi_dem.rom import layout as L
from sgi_dem.rom.model import RomConfigError, RomModel
from sgi_dem.trial import ControllerFactory, SimState, TrialResult


class RomTrial:
    """The ROM as a step-wise plant (see the module docstring); time in s, SI throughout."""

    def __init__(self, model: RomModel, condition: TrialCondition) -> None:
        if condition.side_wall.present:
            raise RomConfigError('condition.side_wall', condition.side_wall.value,
                                 'side walls are not modelled by the ROM (use the DEM)')
        if condition.ballast_units != model.mass.n_ballast:
            raise RomConfigError('condition.ballast_units', condition.ballast_units,
                                 f'the model was built for {model.mass.n_ballast}')
        self.model = model
        self.scene = model.scene
        self.condition = condition
        self.mass = model.mass
        self._state = model.init()
        self._duty = 0.0
        self._time_s = 0.0  # plant time; the kernel's clock counts from the release
        self.release_time_s: float | None = None
        self._carry_s = 0.0

    @property
    def dt(self) -> float:
        return self.model.dt_s

    @property
    def sim_time_s(self) -> float:
        return self._time_s

    @property
    def released(self) -> bool:
        return self.release_time_s is not None

    @property
    def pump_duty(self) -> float:
        return self._duty

    @property
    def bladder_radius_m(self) -> float:
        return self.model.bubble_radius(self._state)

    def release(self) -> float:
        if self.released:
            raise TrialError(f'released twice (first at {self.release_time_s!r} s)')
        self.release_time_s = self._time_s
        return self.release_time_s

    def set_pump(self, duty: float) -> None:
        duty = float(duty)
        if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
            raise TrialError(f'pump duty {duty!r} outside [0, 1]')
        self._duty = duty

    def step(self, dt_out: float) -> SimState:
        """Advance by dt_out s (whole ROM steps; the remainder carries over)."""
        if not math.isfinite(dt_out) or dt_out <= 0.0:
            raise TrialError(f'dt_out = {dt_out!r} s not a positive duration')
        self._carry_s += dt_out
        n = int(round(self._carry_s / self.dt))
        if n <= 0:
            return self.state()
        self._carry_s -= n * self.dt
        self._time_s += n * self.dt
        if not self.released:
            # held in the magnet: only the bladder (mode on) changes
            if self._duty > 0.0:
                p = self.model.params
                v_max = 4.0 / 3.0 * math.pi * p[L.P_R_MAX] ** 3
                self._state[L.S_INFLATED] = 1.0
                self._state[L.S_VOLUME] = min(v_max, self._state[L.S_VOLUME]
                                            + self._duty * p[L.P_VOLUME_RATE] * n * self.dt)
            return self.state()
        self.model.step(self._state, n, self._duty)
        return self.state()

    def state(self) -> SimState:
        s = self._state
        fx, fy = float(s[L.S_FX]), float(s[L.S_FY])
        # the DEM reports the contact torque about the centre of mass
        c, si = math.cos(s[L.S_THETA]), math.sin(s[L.S_THETA])
        ox, oy = self.mass.com_offset_body_m
        rx, ry = c * ox - si * oy, si * ox + c * oy
        return SimState(sim_time_s=self._time_s, t_s=float(s[L.S_T]), released=self.released,
                        x=float(s[L.S_X]), y=float(s[L.S_Y]), theta=float(s[L.S_THETA]),
                        vx=float(s[L.S_VX]), vy=float(s[L.S_VY]), omega=float(s[L.S_OMEGA]),
                        fx=fx, fy=fy, torque=float(s[L.S_TORQUE]) - (rx * fy - ry * fx),
                        bladder_torque=float(s[L.S_TORQUE_BUBBLE]), pump_duty=self._duty,
                        bladder_radius_m=self.bladder_radius_m)


def run_rom_trial(model: RomModel, condition: TrialCondition, controller: ControllerFactory,
                  duration_s: float = 0.6, sample_rate_hz: float = 500.0) -> TrialResult:
    """A whole ROM trial, the controller fed with omega at sample_rate_hz (as
    :func:`sgi_dem.trial.run_trial`, whose TrialResult it returns)."""
    if not math.isfinite(duration_s) or duration_s <= 0.0:
        raise TrialError(f'duration_s = {duration_s!r} not positive')
    if not math.isfinite(sample_rate_hz) or not 1.0 <= sample_rate_hz <= 1e5:
        raise TrialError(f'sample_rate_hz = {sample_rate_hz!r} not in [1, 1e5]')
    wall0 = time.perf_counter()
    trial = RomTrial(model, condition)
    pump = controller(condition)
    t_release = trial.release()
    trial.set_pump(pump.start(t_release))
    rows = [trial.state()]
    t0: float | None = 0.0 if trial.pump_duty > 0.0 else None
    period = 1.0 / sample_rate_hz
    for _ in range(int(round(duration_s * sample_rate_hz))):
        st = trial.step(period)
        duty = pump.sample(st.sim_time_s, st.omega)
        if t0 is None and duty > 0.0:
            t0 = st.sim_time_s - t_release
        trial.set_pump(duty)
        rows.append(st)
    pump.stop(trial.sim_time_s)
    series = {name: np.array([getattr(r, attr) for r in rows]) for name, attr in (
        ('t', 't_s'), ('x', 'x'), ('y', 'y'), ('theta', 'theta'), ('vx', 'vx'), ('vy', 'vy'),
        ('omega', 'omega'), ('torque', 'torque'), ('bladder_torque', 'bladder_torque'),
        ('pump_duty', 'pump_duty'), ('bladder_radius', 'bladder_radius_m'))}
    return TrialResult(
        condition=condition, seed=-1, series=series, t0_s=t0,
        final_rotation_deg=float(math.degrees(series['theta'][-1] - series['theta'][0])),
        drift_m=float(series['x'][-1] - series['x'][0]),
        z_max_m=float(series['y'][0] - np.min(series['y'])),
        wall_s=time.perf_counter() - wall0, dt_s=model.dt_s, n_grains=0,
        bed_from_cache=False, extra={'plant': 'rom', 'mass_kg': model.mass.mass_kg})


@dataclass(frozen=True)
class RomOutcome:
    """The figures of a ROM trial: rotation (deg, CCW +), drift (m, left -), deepest
    penetration of the centre (m), t0 (s since release; None: the pump never ran)."""

    final_rotation_deg: float
    drift_m: float
    z_max_m: float
    t0_s: float | None


def simulate(model: RomModel, condition: TrialCondition, duration_s: float = 0.6,
             sample_rate_hz: float = 500.0) -> RomOutcome:
    """The trial of :func:`run_rom_trial` with the lab's rule (latched, one-sample debounce,
    pump at the condition's duty) in the kernel: the same figures, one or two kernel calls."""
    if condition.side_wall.present:
        raise RomConfigError('condition.side_wall', condition.side_wall.value,
                             'side walls are not modelled by the ROM (use the DEM)')
    period_steps = (1.0 / sample_rate_hz) / model.dt_s
    rule_every = int(round(period_steps))
    if rule_every < 1 or abs(period_steps - rule_every) > 1e-9:
        raise RomConfigError('sample_rate_hz', sample_rate_hz,
                             f'its period must be a whole number of ROM steps ({model.dt_s} s)')
    n_total = int(round(duration_s * sample_rate_hz)) * rule_every
    state = model.init()
    t0: float | None = None
    if condition.mode is Mode.ON:
        t0 = 0.0
        model.step(state, n_total, condition.duty)
    elif condition.mode is Mode.THRESHOLD:
        done, fired = model.step(state, n_total, 0.0, math.radians(condition.omega_start_dps),
                                 rule_every)
        if fired:
            t0 = float(state[L.S_T])
            model.step(state, n_total - done, condition.duty)
    else:
        model.step(state, n_total, 0.0)
    return RomOutcome(final_rotation_deg=math.degrees(float(state[L.S_THETA])),
                      drift_m=float(state[L.S_X]),
                      z_max_m=float(model.radius_m - state[L.S_Y_MIN]), t0_s=t0)
