"""The controller's settings: one frozen dataclass, validated in one place.

Every consumer (the node's parameter callback, the trial runner, the simulation, the offline
what-if analysis) builds a :class:`ControllerConfig` and calls :meth:`ControllerConfig.validate`,
so a bad value is refused with the same reason everywhere. Angular rates are in deg/s here
because the paper and the firmware state the threshold in deg/s (``omega_start = 70 deg/s``);
the rule converts once to rad/s, the unit of ``sensor_msgs/Imu``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
import math
from typing import Any

from sgi_common.condition import OMEGA_START_MAX_DPS, Mode, Placement
from sgi_common.control.errors import ConfigError
from sgi_common.firmware.wire import MAX_ON_MAX_MS, MAX_ON_MIN_MS
from sgi_common.params import ParamSpec, by_name

# The trial condition's (sgi_common.condition) names, as the node's string parameters take them.
MODES = tuple(m.value for m in Mode)
PLACEMENTS = tuple(p.value for p in Placement)

# Upper bounds (OMEGA_START_MAX_DPS: the gyro's largest range): the bladder needs ~0.1 s to
# inflate, a minute is far beyond a trial.
MAX_INFLATION_LIMIT_S = 60.0
IMU_SILENCE_LIMIT_S = 10.0
DEBOUNCE_LIMIT = 1000


def _finite(field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, value, 'must be a number')
    if not math.isfinite(value):
        raise ConfigError(field, value, 'must be finite')
    return float(value)


@dataclass(frozen=True)
class ControllerConfig:
    """What the threshold rule does once armed.

    Attributes:
        mode: ``off`` (pump never on), ``threshold`` (the paper's rule), ``on`` (pump on as soon
            as armed: the paper's "ON" bar of Fig. 3b).
        omega_start_dps: threshold on |omega_z| in deg/s, 0 < value < 2000 (paper: 70).
        duty: PWM duty of the pump while on, 0 < duty <= 1.
        latch: True: once on, the pump stays on until disarm (the paper). False: off again
            when |omega| < omega_start - hysteresis, on again at the next crossing.
        hysteresis_dps: deg/s, 0 <= value < omega_start; only used with ``latch`` False.
        debounce_samples: N >= 1 consecutive samples with |omega| >= omega_start trigger.
        max_inflation_s: s of accumulated pump-on time after which the pump goes off and stays
            off until disarm (protects the bladder), > 0.
        imu_silence_timeout_s: s without an IMU sample while armed -> pump off + fault, > 0.
    """

    mode: str = 'threshold'
    omega_start_dps: float = 70.0
    duty: float = 1.0
    latch: bool = True
    hysteresis_dps: float = 0.0
    debounce_samples: int = 1
    max_inflation_s: float = 2.0
    # > the bridge's request_timeout_s + poll_period_s (0.3 + 0.01 s by default): one slow
    # poll must not latch the fault (docs/interfaces.md, the IMU-silence rule).
    imu_silence_timeout_s: float = 0.5

    def validate(self) -> ControllerConfig:
        """Return self if every field is valid; else raise :class:`ConfigError` (first bad one)."""
        if self.mode not in MODES:
            raise ConfigError('mode', self.mode, f'must be one of {", ".join(MODES)}')
        omega = _finite('omega_start_dps', self.omega_start_dps)
        if not 0.0 < omega < OMEGA_START_MAX_DPS:
            raise ConfigError('omega_start_dps', self.omega_start_dps,
                              f'must be > 0 and < {OMEGA_START_MAX_DPS:g} deg/s')
        duty = _finite('duty', self.duty)
        if not 0.0 < duty <= 1.0:
            raise ConfigError('duty', self.duty, 'must be > 0 and <= 1')
        if not isinstance(self.latch, bool):
            raise ConfigError('latch', self.latch, 'must be a bool')
        hysteresis = _finite('hysteresis_dps', self.hysteresis_dps)
        if not 0.0 <= hysteresis < omega:
            raise ConfigError('hysteresis_dps', self.hysteresis_dps,
                              f'must be >= 0 and < omega_start_dps ({omega:g} deg/s)')
        if isinstance(self.debounce_samples, bool) or not isinstance(self.debounce_samples, int):
            raise ConfigError('debounce_samples', self.debounce_samples, 'must be an integer')
        if not 1 <= self.debounce_samples <= DEBOUNCE_LIMIT:
            raise ConfigError('debounce_samples', self.debounce_samples,
                              f'must be >= 1 and <= {DEBOUNCE_LIMIT}')
        inflation = _finite('max_inflation_s', self.max_inflation_s)
        if not 0.0 < inflation <= MAX_INFLATION_LIMIT_S:
            raise ConfigError('max_inflation_s', self.max_inflation_s,
                              f'must be > 0 and <= {MAX_INFLATION_LIMIT_S:g} s')
        silence = _finite('imu_silence_timeout_s', self.imu_silence_timeout_s)
        if not 0.0 < silence <= IMU_SILENCE_LIMIT_S:
            raise ConfigError('imu_silence_timeout_s', self.imu_silence_timeout_s,
                              f'must be > 0 and <= {IMU_SILENCE_LIMIT_S:g} s')
        return self

    def with_changes(self, **changes: Any) -> ControllerConfig:
        """A validated copy with ``changes`` applied (unknown names raise ConfigError)."""
        known = {f.name for f in fields(self)}
        for name in changes:
            if name not in known:
                raise ConfigError(name, changes[name], 'is not a controller setting')
        return replace(self, **changes).validate()

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready) of every field."""
        return asdict(self)

    def condition(self) -> str:
        """Short human-readable condition, e.g. ``threshold 70 deg/s duty 1 latch``."""
        if self.mode != 'threshold':
            return self.mode if self.mode == 'off' else f'on duty {self.duty:g}'
        text = f'threshold {self.omega_start_dps:g} deg/s duty {self.duty:g}'
        text += ' latch' if self.latch else f' unlatched hyst {self.hysteresis_dps:g} deg/s'
        if self.debounce_samples > 1:
            text += f' debounce {self.debounce_samples}'
        return text


def validate_placement(placement: Any) -> str:
    """Return ``placement`` if it is ``onboard`` or ``offboard``; else raise ConfigError."""
    if placement not in PLACEMENTS:
        raise ConfigError('placement', placement, f'must be one of {", ".join(PLACEMENTS)}')
    return placement


def onboard_limitations(config: ControllerConfig) -> str | None:
    """Why the firmware cannot run ``config`` itself (None if it can).

    The firmware's autonomous mode (esp32_http_api.md) triggers on ONE sample with
    |gz| >= omega_start and, unlatched, turns off as soon as |gz| < omega_start: it knows no
    debounce and no hysteresis, so those settings cannot be honoured on board.
    """
    if config.mode != 'threshold':
        return None
    if config.debounce_samples != 1:
        return (f'debounce_samples={config.debounce_samples}: the firmware triggers on one '
                'sample; use placement offboard')
    if not config.latch and config.hysteresis_dps != 0.0:
        return (f'hysteresis_dps={config.hysteresis_dps!r}: the firmware has no hysteresis; '
                'use placement offboard')
    if config.max_inflation_s * 1000.0 > MAX_ON_MAX_MS:
        return (f"max_inflation_s={config.max_inflation_s!r}: the firmware's own limit "
                f'(max_on_ms) is at most {MAX_ON_MAX_MS / 1000:g} s; use placement offboard '
                'or a shorter max_inflation_s')
    return None


def onboard_max_on_ms(config: ControllerConfig) -> int:
    """The firmware's ``max_on_ms`` (contract 1.1) for ``config``'s ``max_inflation_s``: the
    board stops the pump it started after that long even if the PC is gone."""
    return min(max(round(config.max_inflation_s * 1000.0), MAX_ON_MIN_MS), MAX_ON_MAX_MS)


# controller_node's parameters: one table (declarations, descriptors, checks, the shipped
# config/controller_node.yaml and docs/interfaces/controller_node.md all come from it).
# Cross-field rules (hysteresis below the threshold) stay in ControllerConfig.validate.
CONDITION_PARAMETERS = ('mode', 'omega_start_dps', 'duty', 'latch', 'hysteresis_dps',
                        'debounce_samples', 'max_inflation_s', 'imu_silence_timeout_s',
                        'placement')
ARM_TIMEOUT_RANGE_S = (0.1, 30.0)
PUMP_OFF_TIMEOUT_RANGE_S = (0.1, 30.0)


def _ros_node_name(name: str) -> str | None:
    if not name or not all(c.isalnum() or c in '_/' for c in name):
        return 'must be a non-empty ROS node name'
    return None


def normalize_mode(mode: Any) -> Any:
    """YAML 1.1 (ROS parameter files, ``-p mode:=on``) reads ``on``/``off`` as booleans."""
    if isinstance(mode, bool):
        return 'on' if mode else 'off'
    return mode


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('mode', 'threshold', "off: pump never on; threshold: the paper's rule; on: pump "
              'on as soon as armed (the paper\'s "ON" bar); YAML booleans on/off '
              '(-p mode:=on) are read as on/off', choices=MODES, dynamic_typing=True,
              convert=normalize_mode),
    ParamSpec('placement', 'onboard', 'onboard: the firmware decides (autonomous mode); '
              'offboard: this node decides and commands pump/command', choices=PLACEMENTS),
    ParamSpec('omega_start_dps', 70.0, 'trigger threshold on |omega_z|', 'deg/s', 0.0,
              OMEGA_START_MAX_DPS, min_exclusive=True, max_exclusive=True),
    ParamSpec('duty', 1.0, 'pump PWM duty while on', '', 0.0, 1.0, min_exclusive=True),
    ParamSpec('latch', True, 'true: pump stays on until disarm; false: off when |omega_z| < '
              'omega_start_dps - hysteresis_dps, on again at the next trigger (only the first '
              'is a controller/trigger)'),
    ParamSpec('hysteresis_dps', 0.0, 'how far below omega_start_dps |omega_z| must fall before '
              'the pump goes off again (latch false only); < omega_start_dps', 'deg/s', 0.0,
              OMEGA_START_MAX_DPS, max_exclusive=True),
    ParamSpec('debounce_samples', 1, 'consecutive samples at or above the threshold to '
              'trigger', 'samples', 1, DEBOUNCE_LIMIT),
    ParamSpec('max_inflation_s', 2.0, 'accumulated pump-on time after which the pump goes off '
              'for the rest of the trial (bladder protection); applies to mode on too', 's',
              0.0,
              MAX_INFLATION_LIMIT_S, min_exclusive=True),
    ParamSpec('imu_silence_timeout_s', 0.5, 'no IMU message (arrival time) for this long while '
              'armed -> pump off, fault imu_silence latched until disarm, ERROR diagnostic; '
              'must exceed the bridge request_timeout_s + poll_period_s', 's',
              0.0, IMU_SILENCE_LIMIT_S, min_exclusive=True),
    ParamSpec('bridge_node', 'bridge_node', 'name of the bridge node whose autonomous.* '
              'parameters are set on arm (onboard placement); fixed at start-up',
              validator=_ros_node_name),
    ParamSpec('arm_timeout_s', 3.0, 'time allowed for each bridge call during arm/disarm',
              's', *ARM_TIMEOUT_RANGE_S),
    ParamSpec('pump_off_timeout_s', 1.5, 'after an off command (disarm, IMU-silence fault, '
              'max inflation, shutdown) the board must report duty 0 on pump/duty within this '
              'long (steady time), else disarm fails and /diagnostics shows ERROR with the '
              'reason', 's', *PUMP_OFF_TIMEOUT_RANGE_S),
    ParamSpec('require_pump_claim', True, 'claim the pump (pump/claim of the bridge or '
              'sim_node) at arm and send its heartbeat while armed; false only for replays and '
              'checks with no pump owner: the bridge refuses a pump command without the claim',
              read_only=True),
)
PARAMETERS_BY_NAME = by_name(PARAMETERS)


def config_from_values(values: dict[str, Any]) -> ControllerConfig:
    """A validated ControllerConfig from parameter values keyed by parameter name."""
    known = {f.name for f in fields(ControllerConfig)}
    chosen = {k: v for k, v in values.items() if k in known}
    if 'mode' in chosen:
        chosen['mode'] = normalize_mode(chosen['mode'])
    return ControllerConfig(**chosen).validate()
