"""The plant the simulation node drives: one interface, two implementations.

* :class:`DemPlant` - the DEM scene (:class:`sgi_dem.trial.SimTrial`): the
  intruder in a prepared granular bed, the bladder growing while the pump runs.
* :class:`ScriptedPlant` - the bridge's :class:`sgi_bridge.motion.ScriptedRotation` with
  ``reactive=True``: a scripted stand-in (NOT physics) for the node's mechanics: the paper's
  passive rotation profile, decaying once the pump runs.

Times are seconds of plant time, 0 at the plant's creation; the node maps them to ROS sim
time. Angles are rad, counter-clockwise positive (seen by the camera); positions in
``sgi_cell`` (m); torques N m about +z (CCW positive).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import TYPE_CHECKING, Protocol

from sgi_common.condition import ConditionError, Mode, PlantKind, SideWall, TrialCondition
from sgi_dem.bladder import BladderModel
from sgi_dem.scene import BladderConfig

from sgi_sim.sim_errors import PlantError, SimConfigError

if TYPE_CHECKING:  # the engine is imported only by the plants that need it
    from sgi_dem.trial import RestDetector

PLANTS = tuple(k.value for k in PlantKind)



@dataclass(frozen=True, slots=True)
class PlantState:
    """Ground truth of the intruder at ``t_s`` (SI, ``sgi_cell``; see the module docstring).

    ``x_m, y_m``: centre of mass. ``torque_z_nm``: net torque on the intruder about its CoM;
    ``bladder_torque_z_nm``: the bladder's share of it (0 in the scripted plant, which has no
    forces). ``bladder_radius_m``: current bladder radius.
    """

    t_s: float
    released: bool
    x_m: float
    y_m: float
    theta_rad: float
    vx_m_s: float
    vy_m_s: float
    omega_rad_s: float
    torque_z_nm: float
    bladder_torque_z_nm: float
    bladder_radius_m: float
    pump_duty: float


class Plant(Protocol):
    """What the node needs from a plant. ``advance`` is the only expensive call."""

    name: str

    def release(self) -> None:
        """Open the magnet now: the intruder starts falling (idempotent)."""

    def set_pump(self, duty: float) -> None:
        """Pump PWM duty 0..1 from now on."""

    def advance(self, dt_s: float) -> PlantState:
        """Advance by ``dt_s`` seconds of plant time and return the new state."""

    def state(self) -> PlantState:
        """The current state (cheap)."""


def check_duty(duty: float) -> float:
    """The pump duty as a float in [0, 1], or :class:`SimConfigError` with the bad value."""
    value = float(duty)
    if not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise SimConfigError('pump duty', duty, 'must be a finite number in [0, 1]')
    return value


class ScriptedPlant:
    """A scripted rotation about a fixed CoM (the node-mechanics stand-in, not physics).

    ``motion`` is a :class:`sgi_bridge.motion.MotionSource` (default ``ScriptedRotation(
    reactive=True)``); its z angular velocity is integrated (trapezoid, <= 0.5 ms steps) into
    theta. The bladder grows with the paper's volume rate so the pump visibly acts.
    """

    name = 'scripted'
    com_offset_body_m = (0.0, 0.0)

    def __init__(self, motion=None, x_m: float = 0.0, y_m: float = 0.05,
                 max_substep_s: float = 5e-4) -> None:
        if motion is None:
            from sgi_bridge.motion import ScriptedRotation
            motion = ScriptedRotation(reactive=True)
        self._motion = motion
        self._x, self._y = x_m, y_m
        self._max_substep = max_substep_s
        self._t = 0.0
        self._t_release: float | None = None
        self._theta = 0.0
        self._omega = 0.0
        self._duty = 0.0
        self._bladder = BladderModel(BladderConfig())

    def release(self) -> None:
        if self._t_release is None:
            self._t_release = self._t
            self._motion.on_release(self._t)
            if self._duty > 0.0:
                # Mode "on": the pump was started before the release; the motion forgets
                # pump history at a release, so tell it the pump runs from t = 0.
                self._motion.on_pump(self._duty, 0.0)

    def set_pump(self, duty: float) -> None:
        duty = check_duty(duty)
        if duty != self._duty:
            self._duty = duty
            self._motion.on_pump(duty, self._since_release())
            self._bladder.set_duty(duty)

    def advance(self, dt_s: float) -> PlantState:
        if not dt_s > 0.0:
            raise PlantError(f'advance needs dt_s > 0, got {dt_s!r}')
        n = max(1, math.ceil(dt_s / self._max_substep - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._t += h
            since = self._since_release()
            if since is not None and hasattr(self._motion, 'omega_theta'):
                # The scripted profiles know their exact angle: no integration error.
                self._omega, self._theta = self._motion.omega_theta(since)
            else:
                omega_next = self._omega_at(since)
                self._theta += 0.5 * (self._omega + omega_next) * h
                self._omega = omega_next
            self._bladder.advance(h)
        return self.state()

    def state(self) -> PlantState:
        return PlantState(
            t_s=self._t, released=self._t_release is not None, x_m=self._x, y_m=self._y,
            theta_rad=self._theta, vx_m_s=0.0, vy_m_s=0.0, omega_rad_s=self._omega,
            torque_z_nm=0.0, bladder_torque_z_nm=0.0,
            bladder_radius_m=self._bladder.target_radius_m, pump_duty=self._duty)

    def _since_release(self) -> float | None:
        return None if self._t_release is None else self._t - self._t_release

    def _omega_at(self, t_since: float | None) -> float:
        if t_since is None:
            return 0.0
        omega_body, _ = self._motion.sample(t_since)
        return float(omega_body[2])


class DemPlant:
    """The step-wise DEM trial (:class:`sgi_dem.trial.SimTrial`) behind the interface.

    ``trial`` is a constructed ``SimTrial`` (prepared bed, intruder held at the surface).
    SimTrial reports the disk's geometric centre in the DEM region's coordinates (floor at
    y = 0); this adapter reports the centre of MASS in ``sgi_cell`` (origin at the free
    surface above the release point: x_cell = x - x_c0, y_cell = y - (y_c0 - R)), with
    v_com = v_centre + omega z x r_com (r_com = R(theta) com_offset_body).
    """

    name = 'dem'

    def __init__(self, trial) -> None:
        self._trial = trial
        self._duty = 0.0
        first = trial.state()
        radius = float(trial.scene.intruder.radius_m)
        self._origin = (float(first.x), float(first.y) - radius)
        self.com_offset_body_m = tuple(float(v) for v in trial.mass.com_offset_body_m)
        self._state = self._read()

    @classmethod
    def from_settings(cls, ballast: int, bed_seed: int, scene_file: str = '',
                      log=None, side_wall: SideWall | str | None = None,
                      side_wall_gap_m: float = 0.01, threads: int = 1,
                      scene_changes: dict | None = None) -> DemPlant:
        """Build the SimTrial (bed from the cache, or prepared and cached now: slow once).

        ``side_wall`` none/None (periodic region, released at its centre) or left/right: a
        walled region (its own bed), the intruder released ``side_wall_gap_m`` (m, rim to
        wall) from that wall, the bladder on the side away from it
        (:func:`sgi_dem.trial.scene_for`). ``threads``: the engine's numba threads (results
        are bit-identical for any count). ``scene_changes``: SceneConfig.with_changes keywords
        (a rung of the fidelity ladder, :data:`sgi_dem.ladder.RUNGS`; none changes the bed).
        """
        from sgi_dem.scene import SceneConfig, default_scene
        from sgi_dem.trial import SimTrial

        scene = SceneConfig.from_yaml(scene_file) if scene_file else default_scene()
        if scene_changes:
            scene = scene.with_changes(**scene_changes)
        try:
            # The controller is the ROS graph's: the plant itself runs passive (mode off).
            condition = TrialCondition(ballast_units=int(ballast), mode=Mode.OFF,
                                       side_wall=side_wall,
                                       side_wall_gap_m=float(side_wall_gap_m))
        except ConditionError as exc:
            raise SimConfigError('dem.side_wall, dem.side_wall_gap_m',
                                 (side_wall, side_wall_gap_m), str(exc)) from exc
        return cls(SimTrial(scene, condition, seed=int(bed_seed), log=log,
                            threads=int(threads)))

    @property
    def release_x_region_m(self) -> float:
        """x of the disk's centre at the release in the DEM region (m; walled: 0..width).

        ``sgi_cell`` has its origin above the release point, so a pose x_cell is the region
        x_cell + release_x_region_m (what puts the intruder R + gap from a left wall)."""
        return self._origin[0]

    @property
    def wall_x_cell_m(self) -> float | None:
        """x of the side wall's face in ``sgi_cell`` (m), None without a side wall."""
        side = self._trial.condition.side_wall
        if not side.present:
            return None
        wall = 0.0 if side is SideWall.LEFT else float(self._trial.scene.region_width_m)
        return wall - self._origin[0]

    @property
    def trial(self):
        return self._trial

    def release(self) -> None:
        if not self._trial.released:
            self._trial.release()
            self._state = self._read()

    def set_pump(self, duty: float) -> None:
        duty = check_duty(duty)
        self._trial.set_pump(duty)
        self._duty = duty

    def advance(self, dt_s: float) -> PlantState:
        if not dt_s > 0.0:
            raise PlantError(f'advance needs dt_s > 0, got {dt_s!r}')
        self._trial.step(dt_s)
        self._state = self._read()
        return self._state

    def state(self) -> PlantState:
        return self._state

    def _read(self) -> PlantState:
        s = self._trial.state()
        c, si = math.cos(s.theta), math.sin(s.theta)
        ox, oy = self.com_offset_body_m
        rx, ry = c * ox - si * oy, si * ox + c * oy
        return PlantState(
            t_s=float(s.sim_time_s), released=bool(s.released),
            x_m=float(s.x) + rx - self._origin[0], y_m=float(s.y) + ry - self._origin[1],
            theta_rad=float(s.theta), vx_m_s=float(s.vx) - s.omega * ry,
            vy_m_s=float(s.vy) + s.omega * rx, omega_rad_s=float(s.omega),
            torque_z_nm=float(s.torque), bladder_torque_z_nm=float(s.bladder_torque),
            bladder_radius_m=float(s.bladder_radius_m), pump_duty=self._duty)


class RomPlant(DemPlant):
    """The reduced-order model (:class:`sgi_dem.rom.trial.RomTrial`) behind the same adapter
    as the DEM: the same frames, signs and units (the centre of mass in ``sgi_cell``)."""

    name = 'rom'

    def __init__(self, trial, coefficients_source: str = '') -> None:
        super().__init__(trial)
        self.coefficients_source = coefficients_source

    @classmethod
    def from_settings(cls, ballast: int, scene_file: str = '',
                      coefficients_file: str = '') -> RomPlant:
        """The ROM of the scene (default: the project's) with the fitted coefficients
        (default: the package's file); errors name the setting."""
        from sgi_dem.rom.model import RomError, RomModel, load_coefficients
        from sgi_dem.rom.trial import RomTrial
        from sgi_dem.scene import SceneConfig, default_scene

        try:
            scene = SceneConfig.from_yaml(scene_file) if scene_file else default_scene()
            coefficients, record = load_coefficients(coefficients_file or None)
            condition = TrialCondition(ballast_units=int(ballast), mode=Mode.OFF)
            trial = RomTrial(RomModel(scene, int(ballast), coefficients), condition)
        except (RomError, ConditionError) as exc:
            raise SimConfigError('dem.ballast, dem.scene_file, rom.coefficients_file',
                                 (ballast, scene_file, coefficients_file), str(exc)) from exc
        source = coefficients_file or 'packaged'
        return cls(trial, f'{source} (fitted {record.get("date", "?")})')


class HoldAfter:
    """Wraps a plant so it only computes while the intruder moves: from the release for
    ``duration_s``.

    Before the release the intruder hangs in the magnet over a prepared bed at rest: the
    wrapped plant is not advanced (time passes, the state is the held one), so a DEM bed
    costs nothing while the gyro is calibrated - except while the pump inflates the bladder
    (mode on): then the plant is advanced, the intruder held, until an advance leaves the
    bladder's radius unchanged (full, or stalled against the grains). The paper's intruder
    stops within ~0.6 s; past ``duration_s`` the plant is no longer advanced, the pose is
    held and rates read 0. With ``rest`` (:class:`sgi_dem.trial.RestDetector`, the
    stop_at_rest rung) it is held as soon as the intruder is at rest, if that comes first.
    """

    def __init__(self, plant: Plant, duration_s: float,
                 rest: RestDetector | None = None) -> None:
        if not math.isfinite(duration_s) or duration_s <= 0.0:
            raise SimConfigError('physics_duration_s', duration_s, 'must be > 0 s')
        self.name = plant.name
        self.inner = plant
        self.duration_s = duration_s
        self.rest = rest
        self.stopped_at_rest_s: float | None = None
        self._t_release: float | None = None
        self._held: PlantState | None = None
        self._waiting_s = 0.0
        self._inflating = False  # pump on before the release, the bladder still changing

    @property
    def frozen(self) -> bool:
        return self._held is not None

    def release(self) -> None:
        if self._t_release is None:
            self._t_release = self.inner.state().t_s
        self.inner.release()

    def set_pump(self, duty: float) -> None:
        self.inner.set_pump(duty)
        self._inflating = self._t_release is None and check_duty(duty) > 0.0
        if self._held is not None:
            self._held = replace(self._held, pump_duty=check_duty(duty))

    def advance(self, dt_s: float) -> PlantState:
        if self._held is not None:
            self._held = replace(self._held, t_s=self._held.t_s + dt_s)
            return self._held
        if self._t_release is None and self._inflating:
            before = self.inner.state().bladder_radius_m
            state = self.inner.advance(dt_s)
            self._inflating = state.bladder_radius_m != before
            return replace(state, t_s=state.t_s + self._waiting_s)
        if self._t_release is None:
            self._waiting_s += dt_s
            return replace(self.inner.state(), t_s=self.inner.state().t_s + self._waiting_s)
        state = self.inner.advance(dt_s)
        since_release = state.t_s - self._t_release
        at_rest = self.rest is not None and self.rest.at_rest(
            since_release, state.vx_m_s, state.vy_m_s, state.omega_rad_s,
            state.bladder_radius_m)
        if at_rest:
            self.stopped_at_rest_s = since_release
        if at_rest or since_release >= self.duration_s:
            self._held = replace(state, vx_m_s=0.0, vy_m_s=0.0, omega_rad_s=0.0,
                                 torque_z_nm=0.0, bladder_torque_z_nm=0.0)
            return self._held
        return state

    def state(self) -> PlantState:
        if self._held is not None:
            return self._held
        if self._t_release is None:
            return replace(self.inner.state(), t_s=self.inner.state().t_s + self._waiting_s)
        return self.inner.state()
