"""One trial's numbers and curves from its bag (no rclpy).

Conventions (the paper's): t in s since the release (t = 0); angles in degrees,
counter-clockwise positive as seen by the camera (the gyro's +z, the pose's +theta about
``sgi_cell`` z); x in cm, positive to the right, so a drift to the left is negative; z in cm,
the penetration depth below the release point (positive downward).

theta from the gyro: the firmware subtracts the bias of the last calibration from every
sample; what is left (residual bias, drift since the calibration) is estimated as the mean
rate of the pre-release samples while the intruder hangs at rest in the holder (or, when the
bag holds too few of them, of the samples after it settled: ``bias_source``), subtracted
before integrating, and reported (``bias_residual_dps`` and what it would have added by the
end, ``drift_correction_deg``). ``drift_after_rest_dps`` is the corrected mean rate after the
intruder settled: ~0 if the bias did not drift during the trial, else the drift rate.

t0 (pump on) is the controller's ``controller/trigger`` record of this trial, checked
against the IMU (the controller's own rule, :func:`sgi_common.control.rule.first_trigger_index`,
re-run on the recorded samples must pick the same sample) and against the first
``pump/command`` and ``pump/duty`` > 0 after the arm.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math

import numpy as np
from sgi_common.condition import SideWall
from sgi_common.control.config import ControllerConfig
from sgi_common.control.rule import first_trigger_index

from sgi_analysis.bag_io import TrialBag
from sgi_analysis.errors import TrialDataError

NS = 1e-9
SETTLE_OMEGA_DPS = 5.0  # the trial runner's defaults: at rest below 5 deg/s ...
SETTLE_TIME_S = 0.3     # ... for 0.3 s
PRE_RELEASE_GUARD_S = 0.005  # samples this close before the release may already move
MIN_REST_SAMPLES = 5
CONFIG_KEYS = ('duty', 'latch', 'hysteresis_dps', 'debounce_samples', 'max_inflation_s',
               'imu_silence_timeout_s')


@dataclass
class TrialSeries:
    """Curves of one trial on its own samples (t in s since release)."""

    t_s: np.ndarray
    omega_dps: np.ndarray        # gyro z, bias-corrected
    theta_imu_deg: np.ndarray
    pose_t_s: np.ndarray
    theta_pose_deg: np.ndarray   # relative to the release
    omega_pose_dps: np.ndarray   # d(theta_pose)/dt
    dx_cm: np.ndarray
    z_cm: np.ndarray


@dataclass
class TrialMetrics:
    """The per-trial table row (units in the names; None where not measurable)."""

    trial_id: str
    bag: str
    ballast_units: int | None
    mode: str | None
    omega_start_dps: float | None
    placement: str | None
    side_wall: bool | None       # released next to a wall (left or right); None: unknown
    condition: str
    duration_s: float
    imu_samples: int
    imu_rate_hz: float
    rotation_imu_deg: float
    rotation_pose_deg: float | None
    rotation_deg: float          # the pose's where present (ground truth), else the gyro's
    rotation_source: str
    drift_cm: float | None
    z_max_cm: float | None
    z_final_cm: float | None
    peak_omega_dps: float
    settle_time_s: float | None
    settle_source: str | None
    bias_residual_dps: float | None
    bias_source: str
    drift_correction_deg: float
    drift_after_rest_dps: float | None
    rest_samples: int
    t0_s: float | None
    t0_source: str | None
    t0_imu_s: float | None
    t0_imu_agrees: bool | None
    pump_command_on_s: float | None
    pump_duty_on_s: float | None
    omega_at_trigger_dps: float | None
    summary_rotation_deg: float | None
    warnings: list[str] = field(default_factory=list)

    def row(self) -> dict:
        out = asdict(self)
        out['warnings'] = '; '.join(self.warnings)
        return out


@dataclass
class TrialResult:
    metrics: TrialMetrics
    series: TrialSeries


def condition_label(condition: dict) -> str:
    """``b2 off``, ``b2 threshold 70``, ``b2 on`` (+ `` onboard``, `` wall`` for a left wall,
    `` wall right``): one condition."""
    mode = condition.get('mode')
    parts = [f'b{condition.get("ballast_units")}', str(mode)]
    if mode == 'threshold':
        parts.append(f'{float(condition.get("omega_start_dps", math.nan)):g}')
    if condition.get('placement') == 'onboard':
        parts.append('onboard')
    side = _side_wall(condition.get('side_wall'))
    if side is SideWall.LEFT:
        parts.append('wall')
    elif side is SideWall.RIGHT:
        parts.append('wall right')
    return ' '.join(parts)


def recorded_config(trial: TrialBag) -> dict:
    """The controller's settings of this trial (last ``controller/state`` before release)."""
    release = trial.release_stamp_ns or 0
    config: dict = {}
    for state in trial.controller_states:
        if state.get('log_time_ns', 0) <= release and isinstance(state.get('config'), dict):
            config = state['config']
    return config


def arm_time_ns(trial: TrialBag) -> int | None:
    """Log time of the last ``controller/state`` going armed before the release (ns).

    Going armed: the first armed state after an unarmed one, or the first in the bag. The
    controller publishes its state again while armed (a change of duty, the pump coming
    on): the last armed state before the release is not when it armed, and a mode-on pump
    that came on between the two would be missed.
    """
    release = trial.release_stamp_ns or 0
    states = sorted((s['log_time_ns'], s.get('armed') is True) for s in trial.controller_states
                    if 'log_time_ns' in s and s['log_time_ns'] <= release)
    went_armed = None
    was_armed = False
    for log_time_ns, armed in states:
        if armed and not was_armed:
            went_armed = log_time_ns
        was_armed = armed
    return went_armed


def rule_trigger(trial: TrialBag, omega_start_dps: float, base_config: dict | None = None
                 ) -> tuple[int | None, np.ndarray]:
    """Run the controller's rule over the recorded samples from the arm on.

    Returns (index into the returned stamps or None, stamps_ns fed to the rule). The samples
    are the recorded ``imu/data_raw`` omega_z as the controller received them (no bias
    correction: the controller does not correct either). ``base_config`` (default: the
    trial's recorded controller config) supplies duty, latch, debounce, ...; mode is
    ``threshold`` and ``omega_start_dps`` the given one.
    """
    settings = recorded_config(trial) if base_config is None else base_config
    kwargs = {k: settings[k] for k in CONFIG_KEYS if k in settings}
    config = ControllerConfig(mode='threshold', omega_start_dps=float(omega_start_dps),
                              **kwargs)
    start = arm_time_ns(trial)
    if start is None:
        start = trial.release_stamp_ns
    keep = trial.imu_stamp_ns >= start
    stamps = trial.imu_stamp_ns[keep]
    omega = trial.imu_omega_z_rad_s[keep]
    if stamps.size == 0:
        return None, stamps
    index = first_trigger_index(omega, config, stamps_s=stamps * NS)
    return index, stamps


def _this_trial_trigger(trial: TrialBag) -> dict | None:
    """The ``controller/trigger`` of this trial: stamped after its arm (latched replays of
    older trials' triggers are in the bag too)."""
    start = arm_time_ns(trial)
    if start is None:
        start = trial.release_stamp_ns - int(1e9)
    ours = [t for t in trial.triggers
            if isinstance(t.get('stamp_ns'), int) and t['stamp_ns'] >= start]
    return min(ours, key=lambda t: t['stamp_ns']) if ours else None


def _first_on(times_ns: np.ndarray, duty: np.ndarray, after_ns: int) -> int | None:
    on = np.nonzero((times_ns >= after_ns) & (duty > 0.0))[0]
    return int(times_ns[on[0]]) if on.size else None


def _settle_time(t: np.ndarray, omega_dps: np.ndarray) -> float | None:
    """Start of the first run after the peak with |omega| < 5 deg/s lasting >= 0.3 s."""
    if t.size == 0:
        return None
    peak = int(np.argmax(np.abs(omega_dps)))
    quiet_since: float | None = None
    for i in range(peak, t.size):
        if abs(omega_dps[i]) >= SETTLE_OMEGA_DPS:
            quiet_since = None
            continue
        if quiet_since is None:
            quiet_since = float(t[i])
        if t[i] - quiet_since >= SETTLE_TIME_S:
            return quiet_since
    return None


def _rest_mean(omega_dps: np.ndarray) -> float | None:
    """Mean rate of an at-rest segment (enough samples, all below the settle rate)."""
    if omega_dps.size < MIN_REST_SAMPLES or float(np.max(np.abs(omega_dps))) >= \
            SETTLE_OMEGA_DPS:
        return None
    return float(np.mean(omega_dps))


def _cumtrapz(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y)
    if y.size > 1:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def _interp_at(t_query: float, t: np.ndarray, y: np.ndarray) -> float:
    return float(np.interp(t_query, t, y))


def _optional_float(value) -> float | None:
    try:
        result = float(value)
    except (TypeError, ValueError):
        return None
    return result if math.isfinite(result) else None


def analyze_trial(trial: TrialBag) -> TrialResult:
    """Metrics and curves of one trial (see the module docstring for the conventions)."""
    warnings: list[str] = []
    release = trial.release_stamp_ns
    t_all = (trial.imu_stamp_ns - release) * NS
    omega_all = np.degrees(trial.imu_omega_z_rad_s)
    after = t_all >= 0.0
    if int(after.sum()) < 2:
        raise TrialDataError(trial.path, f'{int(after.sum())} IMU samples after the release '
                                         f'at {release} ns (need >= 2)')
    periods = np.diff(trial.imu_stamp_ns) * NS
    period_s = float(np.median(periods)) if periods.size else math.nan

    # Residual bias: the pre-release rest (hanging in the holder), else the final rest.
    t_after = t_all[after]
    settle_raw = _settle_time(t_after, omega_all[after])
    pre = t_all < -PRE_RELEASE_GUARD_S
    post = np.zeros_like(pre) if settle_raw is None else \
        t_all >= settle_raw + SETTLE_TIME_S * 0.5
    pre_mean = _rest_mean(omega_all[pre])
    post_mean = _rest_mean(omega_all[post])
    rest_samples = int(pre.sum())
    bias, bias_source = pre_mean, 'pre-release rest'
    if bias is None and post_mean is not None:
        bias, bias_source = post_mean, 'final rest'
    if bias is None:
        bias_source = 'none'
        warnings.append(f'no rest segment with >= {MIN_REST_SAMPLES} samples below '
                        f'{SETTLE_OMEGA_DPS:g} deg/s (pre-release: {rest_samples}): '
                        'gyro not bias-corrected')
    t = t_after
    omega = omega_all[after] - (bias or 0.0)
    if t[0] > 0.0 and np.any(~after):
        # Start the integral exactly at the release (interpolate the rate at t = 0).
        w0 = _interp_at(0.0, t_all, omega_all) - (bias or 0.0)
        t = np.concatenate([[0.0], t])
        omega = np.concatenate([[w0], omega])
    theta_imu = _cumtrapz(t, omega)
    duration = float(t[-1])
    settle = _settle_time(t, omega)
    settle_source = 'imu' if settle is not None else None
    if settle is None and _optional_float(trial.summary.get('settle_time_s')) is not None:
        # The bag can stop before 0.3 s of its own rest samples (the runner's bag-stop lags
        # the live stream's at-rest decision): the runner saw the rest, use its time.
        settle, settle_source = float(trial.summary['settle_time_s']), 'trial summary'
    drift_after = None if post_mean is None else post_mean - (bias or 0.0)

    # Pose (ground truth / tracking).
    pose_t = np.empty(0)
    theta_pose = dx = z = omega_pose = np.empty(0)
    rotation_pose = drift = z_max = z_final = None
    if trial.has_pose:
        pose_t_all = (trial.pose_stamp_ns - release) * NS
        theta_unwrapped = np.unwrap(trial.pose_theta_rad)
        keep = pose_t_all >= 0.0
        if int(keep.sum()) >= 2:
            theta0 = _interp_at(0.0, pose_t_all, theta_unwrapped)
            x0 = _interp_at(0.0, pose_t_all, trial.pose_x_m)
            y0 = _interp_at(0.0, pose_t_all, trial.pose_y_m)
            pose_t = pose_t_all[keep]
            theta_pose = np.degrees(theta_unwrapped[keep] - theta0)
            dx = (trial.pose_x_m[keep] - x0) * 100.0
            z = (y0 - trial.pose_y_m[keep]) * 100.0
            omega_pose = np.gradient(theta_pose, pose_t) if pose_t.size > 2 else \
                np.zeros_like(theta_pose)
            rotation_pose = float(theta_pose[-1])
            drift, z_max, z_final = float(dx[-1]), float(np.max(z)), float(z[-1])
        else:
            warnings.append('sim/pose has < 2 samples after the release')

    # t0: the trigger record, checked against the IMU and the pump topics.
    cond = trial.condition
    omega_start = _optional_float(cond.get('omega_start_dps'))
    record = _this_trial_trigger(trial)
    t0 = t0_source = omega_trigger = None
    if record is not None:
        t0 = _optional_float(record.get('t0_s'))
        if t0 is None:
            t0 = (record['stamp_ns'] - release) * NS
        t0_source = str(record.get('source'))
        omega_trigger = _optional_float(record.get('omega_dps'))
    t0_imu = agrees = None
    if cond.get('mode') == 'threshold' and omega_start is not None:
        index, stamps = rule_trigger(trial, omega_start)
        if index is not None:
            t0_imu = (int(stamps[index]) - release) * NS
        if record is not None and t0_imu is not None:
            agrees = abs(t0_imu - t0) <= 0.5 * period_s
        elif record is not None or t0_imu is not None:
            agrees = False
        if agrees is False:
            warnings.append(f't0 {t0} s (trigger record) != {t0_imu} s (rule on the IMU)')
    arm = arm_time_ns(trial) or release
    cmd_on = _first_on(trial.pump_command_ns, trial.pump_command_duty, arm)
    duty_on = _first_on(trial.pump_duty_ns, trial.pump_duty, arm)
    if cond.get('mode') == 'on' and t0 is None:
        # The "ON" condition: pump on at the arm, before the release (and before the bag
        # opened, so the command itself is often not recorded: the latched state is).
        state_on = [s['log_time_ns'] for s in trial.controller_states
                    if s.get('armed') is True and (s.get('pump_duty') or 0) > 0
                    and s.get('log_time_ns', 0) >= arm]
        on_ns = cmd_on if cmd_on is not None else (min(state_on) if state_on else None)
        if on_ns is not None:
            t0 = min(0.0, (on_ns - release) * NS)
            t0_source = 'pump/command' if cmd_on is not None else 'controller/state'
    if t0 is not None and cond.get('mode') == 'threshold':
        # The pump must follow the trigger: a command before it (beyond the controller's
        # float-seconds rounding) or no report of the pump running is worth a look.
        if cmd_on is not None and (cmd_on - release) * NS < t0 - 1e-6:
            warnings.append(f'pump/command on at {(cmd_on - release) * NS:.4f} s, before '
                            f't0 {t0:.4f} s')
        if duty_on is None and trial.pump_duty_ns.size:
            warnings.append('pump/duty never reported the pump on after the trigger')
    if cond.get('mode') == 'on' and duty_on is None and trial.pump_duty_ns.size:
        warnings.append('mode on, but pump/duty never reported the pump on')
    summary_rotation = _optional_float(trial.summary.get('rotation_deg'))

    rotation_imu = float(theta_imu[-1])
    metrics = TrialMetrics(
        trial_id=trial.trial_id, bag=str(trial.path),
        ballast_units=_optional_int(cond.get('ballast_units')), mode=cond.get('mode'),
        omega_start_dps=omega_start, placement=cond.get('placement'),
        side_wall=_side_wall_present(cond.get('side_wall')), condition=condition_label(cond),
        duration_s=duration, imu_samples=int(after.sum()),
        imu_rate_hz=1.0 / period_s if period_s > 0 else math.nan,
        rotation_imu_deg=rotation_imu, rotation_pose_deg=rotation_pose,
        rotation_deg=rotation_pose if rotation_pose is not None else rotation_imu,
        rotation_source='pose' if rotation_pose is not None else 'imu',
        drift_cm=drift, z_max_cm=z_max, z_final_cm=z_final,
        peak_omega_dps=float(np.max(np.abs(omega))), settle_time_s=settle,
        settle_source=settle_source,
        bias_residual_dps=bias, bias_source=bias_source,
        drift_correction_deg=(bias or 0.0) * duration,
        drift_after_rest_dps=drift_after, rest_samples=rest_samples,
        t0_s=t0, t0_source=t0_source, t0_imu_s=t0_imu, t0_imu_agrees=agrees,
        pump_command_on_s=None if cmd_on is None else (cmd_on - release) * NS,
        pump_duty_on_s=None if duty_on is None else (duty_on - release) * NS,
        omega_at_trigger_dps=omega_trigger, summary_rotation_deg=summary_rotation,
        warnings=warnings)
    series = TrialSeries(t, omega, theta_imu, pose_t, theta_pose, omega_pose, dx, z)
    return TrialResult(metrics, series)


def _optional_int(value) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def _side_wall(value) -> SideWall | None:
    """The recorded side wall: none/left/right, or a bool (bags from before walls had a side:
    true = left); None when absent or unreadable."""
    if value is None:
        return None
    try:
        return SideWall.parse(value)
    except ValueError:
        return None


def _side_wall_present(value) -> bool | None:
    side = _side_wall(value)
    return None if side is None else side.present
