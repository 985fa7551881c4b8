"""A simulated SGI trial: prepared bed + intruder + a pump controller handed in by the caller.

Two ways in:

- ``run_trial(scene, condition, seed, controller)``: a whole trial (release, 0.6 s of
  physics, the controller fed with the true omega at the IMU rate) -> ``TrialResult`` (time
  series, t0, final rotation, drift, z_max). ``controller`` is a factory condition ->
  :class:`PumpController`; the lab's threshold rule is
  ``sgi_common.control.trial_controller.threshold_controller`` (the DEM knows no rule).
- ``SimTrial``: the step-wise plant the ROS node drives: ``release()``, ``set_pump(duty)``,
  ``step(dt_out) -> SimState``, ``state()``.

Conventions: x right, y up (m), the disk's geometric centre (the paper's tracked dot);
theta and omega CCW positive (rad, rad/s); torques CCW positive (N m) - the paper's torque
figure uses the opposite sign (negative = CCW). Drift = x(end) - x(release), left negative.
z_max = the largest depth of the centre below its release height (m). Time t = 0 at release.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import math
import time
from typing import Any, Protocol

import numpy as np
from sgi_common.condition import SideWall, TrialCondition
from sgi_common.side_wall import bladder_angle_deg, bladder_faces

from sgi_dem.bed import PreparedBed, get_bed, make_engine
from sgi_dem.bladder import BladderModel
from sgi_dem.errors import TrialError
from sgi_dem.intruder import intruder_mass, resting_height
from sgi_dem.scene import SceneConfig


def scene_for(scene: SceneConfig, condition: TrialCondition) -> SceneConfig:
    """The scene ``condition`` runs in.

    Side-wall conditions need real walls (``periodic_x`` off: the region runs
    0..region_width_m) and the bladder on the side AWAY from the wall, as in the paper (the
    rule: :func:`sgi_common.side_wall.bladder_angle_deg`). Without a wall the scene is
    returned unchanged.
    """
    if not condition.side_wall.present:
        return scene
    changes: dict[str, Any] = {}
    if scene.periodic_x:
        changes['periodic_x'] = False
    angle = scene.bladder.angle_deg
    if bladder_faces(angle, condition.side_wall):
        changes['bladder__angle_deg'] = bladder_angle_deg(angle, condition.side_wall)
    return scene.with_changes(**changes) if changes else scene


@dataclass
class SimState:
    """The plant's state at sim_time_s (see the module docstring for units and signs)."""

    sim_time_s: float
    t_s: float  # since release (0 before release)
    released: bool
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    fx: float
    fy: float
    torque: float
    bladder_torque: float
    pump_duty: float
    bladder_radius_m: float


class SimTrial:
    """A prepared bed with the intruder held on the surface, advanced on demand."""

    def __init__(self, scene: SceneConfig, condition: TrialCondition, seed: int,
                 bed: PreparedBed | None = None, bladder_update_steps: int = 10,
                 settle_s: float = 0.01, use_cache: bool = True, log: Any = None,
                 threads: int | None = None) -> None:
        self.scene = scene_for(scene.validate(), condition)
        self.condition = condition
        self.seed = int(seed)
        self.bed = bed if bed is not None else get_bed(self.scene, seed, use_cache=use_cache,
                                                       log=log)
        if bladder_update_steps < 1:
            raise TrialError(f'bladder_update_steps = {bladder_update_steps!r} < 1')
        self.bladder_update_steps = int(bladder_update_steps)
        self.mass = intruder_mass(self.scene.intruder, condition.ballast_units)
        self._bladder = BladderModel(self.scene.bladder)
        icfg = self.scene.intruder
        width = self.scene.region_width_m
        if condition.side_wall is SideWall.LEFT:
            x_c = icfg.radius_m + condition.side_wall_gap_m
        elif condition.side_wall is SideWall.RIGHT:
            x_c = width - icfg.radius_m - condition.side_wall_gap_m
        else:
            x_c = 0.5 * width
        period = width if self.scene.periodic_x else None
        # Released from rest touching the free surface (a 10 um gap: no initial overlap).
        y_c = resting_height(self.bed.pos, self.bed.radius, x_c, icfg.radius_m, period) + 1e-5
        from sgi_dem.engine import IntruderBody

        body = IntruderBody(x=x_c, y=y_c, theta=0.0, vx=0.0, vy=0.0, omega=0.0,
                            mass=self.mass.mass_kg, inertia_com=self.mass.inertia_com_kg_m2,
                            com_offset_body=self.mass.com_offset_body_m, radius=icfg.radius_m,
                            bladder_angle=math.radians(self.scene.bladder.angle_deg),
                            bladder_radius=self._engine_bladder_radius())
        # threads: results are bit-identical for any count (EngineConfig.threads); 2 pays off
        # only on idle cores, so campaigns running trials side by side keep 1 each.
        self.engine = make_engine(self.scene, self.bed.pos, self.bed.radius, self.bed.mass,
                                  intruder=body, threads=threads)
        self.engine.freeze_intruder(True)
        # The cached bed keeps positions only: contact and plate-friction histories restart
        # at zero, so let the bed take its load again (intruder held) before anything else.
        if not math.isfinite(settle_s) or settle_s < 0.0:
            raise TrialError(f'settle_s = {settle_s!r} not >= 0')
        n_settle = int(round(settle_s / self.engine.dt))
        if n_settle:
            self.engine.step(n_settle)
        self.release_time_s: float | None = None
        self._target_time = self.engine.time

    # --- controls -----------------------------------------------------------------------
    @property
    def dt(self) -> float:
        return float(self.engine.dt)

    @property
    def sim_time_s(self) -> float:
        return float(self.engine.time)

    @property
    def released(self) -> bool:
        return self.release_time_s is not None

    def release(self) -> float:
        """Let the intruder go (from rest); returns the release instant (sim s)."""
        if self.released:
            raise TrialError(f'released twice (first at {self.release_time_s!r} s)')
        self.engine.freeze_intruder(False)
        self.release_time_s = self.sim_time_s
        return self.release_time_s

    def set_pump(self, duty: float) -> None:
        """Pump duty in [0, 1] from now on (0: off)."""
        self._bladder.set_duty(float(duty))

    @property
    def pump_duty(self) -> float:
        return self._bladder.duty

    @property
    def bladder_radius_m(self) -> float:
        return self._bladder.applied_radius_m

    def _engine_bladder_radius(self) -> float:
        """Radius handed to the engine (m): 0 while the bladder has never been inflated.

        The latex film is a drum-head flush with the surface until the pump runs; a 0.1 mm
        disk on the rim would only add a spurious bump (and the engine's overlap guard,
        relative to the smaller radius, would read a grain resting there as a huge overlap).
        """
        b = self._bladder
        if b.pumped_time_s <= 0.0 and b.applied_radius_m <= self.scene.bladder.radius_initial_m:
            return 0.0
        return b.applied_radius_m

    def _bladder_changing(self) -> bool:
        cfg = self.scene.bladder
        b = self._bladder
        if not b.settled:
            return True
        if b.duty > 0.0:
            return b.target_radius_m < cfg.radius_max_m
        return cfg.after_pump == 'deflate' and b.target_radius_m > cfg.radius_initial_m

    def step(self, dt_out: float) -> SimState:
        """Advance by dt_out seconds of physics (whole engine steps, no drift); return state."""
        if not math.isfinite(dt_out) or dt_out <= 0.0:
            raise TrialError(f'dt_out = {dt_out!r} s not a positive duration')
        self._target_time += dt_out
        n_left = int(round((self._target_time - self.engine.time) / self.engine.dt))
        while n_left > 0:
            if self._bladder_changing():
                n = min(n_left, self.bladder_update_steps)
                self._bladder.advance(n * self.engine.dt)
                self.engine.set_bladder_radius(self._engine_bladder_radius())
            else:
                n = n_left
            self.engine.step(n)
            n_left -= n
        return self.state()

    def state(self) -> SimState:
        s = self.engine.intruder_state()
        force = np.asarray(s.force, dtype=float).reshape(-1)
        t_rel = 0.0 if self.release_time_s is None else self.sim_time_s - self.release_time_s
        return SimState(sim_time_s=self.sim_time_s, t_s=t_rel, released=self.released,
                        x=float(s.x), y=float(s.y), theta=float(s.theta), vx=float(s.vx),
                        vy=float(s.vy), omega=float(s.omega), fx=float(force[0]),
                        fy=float(force[1]), torque=float(s.torque),
                        bladder_torque=float(s.bladder_torque), pump_duty=self.pump_duty,
                        bladder_radius_m=self.bladder_radius_m)


SERIES = ('t', 'x', 'y', 'theta', 'vx', 'vy', 'omega', 'torque', 'bladder_torque',
          'pump_duty', 'bladder_radius')


@dataclass
class TrialResult:
    """Time series (from release, at the controller's sample rate) and the trial's figures."""

    condition: TrialCondition
    seed: int
    series: dict[str, np.ndarray]
    t0_s: float | None  # first pump-on instant after release (None: never)
    final_rotation_deg: float  # CCW positive
    drift_m: float  # left negative
    z_max_m: float  # deepest penetration of the centre below its release height
    wall_s: float
    dt_s: float
    n_grains: int
    bed_from_cache: bool
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {'condition': self.condition.to_dict(), 'label': self.condition.label(),
                'seed': self.seed, 't0_s': self.t0_s,
                'final_rotation_deg': self.final_rotation_deg, 'drift_m': self.drift_m,
                'z_max_m': self.z_max_m, 'wall_s': self.wall_s, 'dt_s': self.dt_s,
                'n_grains': self.n_grains, 'bed_from_cache': self.bed_from_cache,
                **self.extra}


@dataclass
class RestDetector:
    """Says when the intruder has come to rest, so a trial can stop computing (a rung of the
    fidelity ladder; the pose is then the final one).

    At rest: the centre slower than ``speed_m_s`` (m/s), the turning slower than
    ``omega_rad_s`` (rad/s) and the bladder not growing, all of it for ``hold_s`` (s) without
    a break. A bladder that grows can set the intruder moving again, and a resting intruder
    turns too slowly to fire a threshold, so nothing of the trial is left to happen.
    """

    speed_m_s: float = 2e-3
    omega_rad_s: float = 0.02
    hold_s: float = 0.05
    _since_s: float | None = field(default=None, repr=False)
    _radius_m: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in ('speed_m_s', 'omega_rad_s', 'hold_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise TrialError(f'RestDetector.{name} = {value!r} must be > 0')

    def at_rest(self, t_s: float, vx: float, vy: float, omega: float,
                bladder_radius_m: float) -> bool:
        """Feed one sample (s, m/s, rad/s, m); True once at rest for hold_s."""
        growing = self._radius_m is not None and bladder_radius_m > self._radius_m
        self._radius_m = bladder_radius_m
        still = (math.hypot(vx, vy) < self.speed_m_s and abs(omega) < self.omega_rad_s
                 and not growing)
        if not still:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = t_s
        return t_s - self._since_s >= self.hold_s


class PumpController(Protocol):
    """Decides the pump during one simulated trial (times in s on the engine's clock).

    The threshold rule behind it lives outside the DEM (see the module docstring); any
    object with these three methods will do (a scripted duty, a what-if rule).
    """

    def start(self, release_time_s: float) -> float:
        """The intruder is released at release_time_s; the pump duty in [0, 1] from now."""

    def sample(self, time_s: float, omega_z_rad_s: float) -> float:
        """One sample of the intruder's omega_z (rad/s, CCW +) at time_s; the duty from now."""

    def stop(self, time_s: float) -> None:
        """The trial is over at time_s."""


ControllerFactory = Callable[[TrialCondition], PumpController]


def run_trial(scene: SceneConfig, condition: TrialCondition, seed: int,
              controller: ControllerFactory, duration_s: float = 0.6,
              sample_rate_hz: float = 500.0, bed: PreparedBed | None = None,
              use_cache: bool = True, log: Any = None,
              threads: int | None = None,
              stop_at_rest: RestDetector | None = None) -> TrialResult:
    """One simulated trial; ``controller(condition)`` sees the true omega at sample_rate_hz.

    Each sample is the state at a whole engine step; the duty the controller returns for it
    applies from that instant on. t0 is the first instant (s since release) with a duty > 0.
    With ``stop_at_rest`` the trial ends once the intruder is at rest (before duration_s);
    ``extra['stopped_at_rest_s']`` says when (s since release), None if it never was.
    """
    if not math.isfinite(duration_s) or duration_s <= 0.0:
        raise TrialError(f'duration_s = {duration_s!r} not positive')
    if not math.isfinite(sample_rate_hz) or not 1.0 <= sample_rate_hz <= 1e5:
        raise TrialError(f'sample_rate_hz = {sample_rate_hz!r} not in [1, 1e5]')
    wall_start = time.perf_counter()
    trial = SimTrial(scene, condition, seed, bed=bed, use_cache=use_cache, log=log,
                     threads=threads)
    pump = controller(condition)
    t_release = trial.release()
    trial.set_pump(pump.start(t_release))
    rows = [trial.state()]
    t0: float | None = 0.0 if trial.pump_duty > 0.0 else None
    n_samples = int(round(duration_s * sample_rate_hz))
    period = 1.0 / sample_rate_hz
    stopped_at_rest_s: float | None = None
    for _ in range(n_samples):
        st = trial.step(period)
        stamp = st.sim_time_s  # the sample's true instant (whole engine steps)
        duty = pump.sample(stamp, st.omega)
        if t0 is None and duty > 0.0:
            t0 = stamp - t_release
        trial.set_pump(duty)
        rows.append(st)
        if stop_at_rest is not None and stop_at_rest.at_rest(
                st.t_s, st.vx, st.vy, st.omega, st.bladder_radius_m):
            stopped_at_rest_s = st.t_s
            break
    pump.stop(trial.sim_time_s)
    series = {
        't': np.array([r.t_s for r in rows]),
        'x': np.array([r.x for r in rows]),
        'y': np.array([r.y for r in rows]),
        'theta': np.array([r.theta for r in rows]),
        'vx': np.array([r.vx for r in rows]),
        'vy': np.array([r.vy for r in rows]),
        'omega': np.array([r.omega for r in rows]),
        'torque': np.array([r.torque for r in rows]),
        'bladder_torque': np.array([r.bladder_torque for r in rows]),
        'pump_duty': np.array([r.pump_duty for r in rows]),
        'bladder_radius': np.array([r.bladder_radius_m for r in rows]),
    }
    return TrialResult(
        condition=condition, seed=int(seed), series=series, t0_s=t0,
        final_rotation_deg=float(math.degrees(series['theta'][-1] - series['theta'][0])),
        drift_m=float(series['x'][-1] - series['x'][0]),
        z_max_m=float(series['y'][0] - np.min(series['y'])),
        wall_s=time.perf_counter() - wall_start, dt_s=trial.dt, n_grains=trial.bed.n_grains,
        bed_from_cache=trial.bed.from_cache,
        extra={'bed_phi_2d': trial.bed.phi_2d, 'mass_kg': trial.mass.mass_kg,
               'inertia_com_kg_m2': trial.mass.inertia_com_kg_m2,
               'com_offset_body_m': list(trial.mass.com_offset_body_m),
               'stopped_at_rest_s': stopped_at_rest_s})


def save_result(result: TrialResult, path: str) -> None:
    """npz with the series and a JSON summary (readable without this package)."""
    import json

    np.savez(path, summary=json.dumps(result.summary()), **result.series)
