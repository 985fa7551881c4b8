"""The simulation node's parameters: defaults, units, ranges, choices (no rclpy).

One table (:data:`PARAMETER_SPECS`) feeds the node's declarations and descriptors, the
validation of every change, ``config/sim_node.yaml`` (a test checks they agree) and
docs/interfaces.md.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from sgi_common.condition import PlantKind, SideWall
from sgi_common.side_wall import GAP_MAX_M

from sgi_sim.sim_errors import SimConfigError

INTERFACES = ('topics', 'http')
SIDE_WALLS = tuple(s.value for s in SideWall)
PLANTS = tuple(k.value for k in PlantKind)
TIME_MODES = ('lockstep', 'free')


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """``bounds``: (lo, hi) inclusive for numbers and for each element of a list (hi
    excluded when ``high_open``); ``choices`` for strings; ``runtime``: may change while the
    node runs (others are read at start)."""

    default: object
    description: str
    bounds: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    runtime: bool = False
    high_open: bool = False


PARAMETER_SPECS: dict[str, ParamSpec] = {
    'interface': ParamSpec('topics', 'topics: play the bridge and release nodes on their '
                           'topics/services; http: serve the firmware HTTP contract '
                           '(the device emulators) so the real bridge and release nodes run',
                           choices=INTERFACES),
    'plant': ParamSpec('dem', 'dem: the DEM scene (sgi_dem.trial.SimTrial); scripted: '
                       "the bridge's ScriptedRotation(reactive) stand-in (not physics)",
                       choices=PLANTS),
    'time_mode': ParamSpec('lockstep', 'lockstep: the next sample waits for the ack of the '
                           'last one on lockstep_ack_topic; free: advance at '
                           'real_time_factor', choices=TIME_MODES),
    'real_time_factor': ParamSpec(1.0, 'sim seconds per wall second when free-running '
                                  '(also lockstep with no ack publisher); 0 = as fast as '
                                  'possible', (0.0, 1000.0), runtime=True),
    'lockstep_ack_topic': ParamSpec('controller/ack', 'std_msgs/Header topic: stamp = the '
                                    'imu/data_raw stamp whose decision is complete'),
    'lockstep_timeout_s': ParamSpec(2.0, 'wall seconds to wait for an ack before advancing '
                                    'anyway (counted as acks_missed)', (0.001, 600.0),
                                    runtime=True),
    'lockstep_wait_for_acker': ParamSpec(False, 'lockstep: take no sample at all until a '
                                         'publisher of lockstep_ack_topic exists (false: '
                                         'free-run at real_time_factor meanwhile)'),
    'actuation_delay_s': ParamSpec(0.005, 'sim seconds from a pump/release command to its '
                                   'effect on the plant (pump spin-up, relay)', (0.0, 1.0)),
    'sim_start_time_s': ParamSpec(1.0, 'sim time of the first sample, s', (0.0, 1.0e6)),
    'physics_duration_s': ParamSpec(1.0, 'sim seconds after the release the plant is '
                                    'simulated; afterwards the intruder is held at rest',
                                    (0.01, 600.0)),
    'release_at_s': ParamSpec(0.0, 'sim time at which the sim opens the magnet by itself '
                              '(no interlocks; 0 = only on magnet/release)', (0.0, 1.0e6)),
    'seed': ParamSpec(0, 'seed of the IMU noise and board ids (the DEM bed: dem.bed_seed)',
                      (0, 2 ** 31 - 1)),
    'frame_id': ParamSpec('sgi_imu', 'frame of imu/data_raw'),
    'cell_frame_id': ParamSpec('sgi_cell', 'frame of the ground truth (sim/*)'),
    'truth_decimation': ParamSpec(1, 'publish sim/* every N-th IMU sample', (1, 1000)),
    'imu.rate_hz': ParamSpec(500, 'MPU-6050 output rate, Hz (100, 200, 250, 500, 1000)',
                             (100, 1000)),
    'imu.gyro_fs_dps': ParamSpec(500, 'gyro full scale, deg/s (250, 500, 1000, 2000)',
                                 (250, 2000)),
    'imu.accel_fs_g': ParamSpec(4, 'accelerometer full scale, g (2, 4, 8, 16)', (2, 16)),
    'imu.offset_from_com_m': ParamSpec([0.0, -0.01], 'sensor position relative to the '
                                       "intruder's centre of mass, body frame [x, y], m",
                                       (-0.05, 0.05)),
    'imu.gyro_bias_dps': ParamSpec([0.4, -0.3, 0.6], "the sensor's own gyro bias "
                                   '[x, y, z], deg/s (what calibrate_gyro removes)',
                                   (-50.0, 50.0)),
    'imu.accel_bias_g': ParamSpec([0.0, 0.0, 0.0], "the sensor's accelerometer bias, g",
                                  (-0.5, 0.5)),
    'imu.noise': ParamSpec(True, 'datasheet white noise on (false: quantization only)'),
    'battery_start_v': ParamSpec(8.6, 'battery voltage at start, V', (5.0, 9.6)),
    'calibration_samples': ParamSpec(256, 'gyro readings averaged by calibrate_gyro',
                                     (16, 2048), runtime=True),
    'autonomous.omega_start_dps': ParamSpec(70.0, 'on-board trigger threshold |gz|, deg/s',
                                            (0.1, 1999.0), runtime=True),
    'autonomous.duty': ParamSpec(1.0, 'pump duty the on-board mode switches on, 0..1',
                                 (0.0, 1.0), runtime=True),
    'autonomous.latch': ParamSpec(True, 'on-board mode keeps the pump on once triggered',
                                  runtime=True),
    'require_magnet_holding': ParamSpec(True, 'release interlock: magnet/hold first',
                                        runtime=True),
    'require_imu': ParamSpec(True, 'release interlock: IMU samples flowing', runtime=True),
    'require_gyro_calibration': ParamSpec(True, 'release interlock: calibrate_gyro after '
                                          'the last hold', runtime=True),
    'require_recording': ParamSpec(True, 'release interlock: recorder/status recording',
                                   runtime=True),
    'imu_silence_timeout_s': ParamSpec(0.5, 'release interlock: IMU silent after, s (sim)',
                                       (0.001, 60.0)),
    'recorder_status_timeout_s': ParamSpec(3.0, 'release interlock: recorder/status older '
                                           'than this is stale, s (sim)', (0.001, 600.0)),
    'dem.ballast': ParamSpec(2, 'ballast units in the intruder (DEM plant)', (0, 3)),
    'dem.bed_seed': ParamSpec(0, 'seed of the prepared bed (DEM plant; cached by scene+seed)',
                              (0, 2 ** 31 - 1)),
    'dem.scene_file': ParamSpec('', 'scene YAML (empty: config/scene_default.yaml)'),
    'dem.side_wall': ParamSpec('none', 'none: periodic region, intruder at its centre; '
                               'left/right: a vertical wall that side (walled region, '
                               'bladder mirrored away from the wall; needs a walled bed)',
                               choices=SIDE_WALLS),
    'dem.side_wall_gap_m': ParamSpec(0.01, 'rim-to-wall gap at the release, m (with '
                                     'dem.side_wall left/right)', (0.0, GAP_MAX_M),
                                     high_open=True),
    'http.token': ParamSpec('', 'bearer token of the emulated boards (http mode; never '
                            'logged)'),
    'diagnostics_period_s': ParamSpec(1.0, 'wall seconds between /diagnostics', (0.05, 60.0)),
}

ALLOWED_RATES_HZ = (100, 200, 250, 500, 1000)
ALLOWED_GYRO_FS = (250, 500, 1000, 2000)
ALLOWED_ACCEL_FS = (2, 4, 8, 16)
_SETS = {'imu.rate_hz': ALLOWED_RATES_HZ, 'imu.gyro_fs_dps': ALLOWED_GYRO_FS,
         'imu.accel_fs_g': ALLOWED_ACCEL_FS}
_LENGTHS = {'imu.offset_from_com_m': 2, 'imu.gyro_bias_dps': 3, 'imu.accel_bias_g': 3}


def check_value(name: str, value: object) -> object:
    """Return ``value`` if acceptable for parameter ``name``; else SimConfigError (reason)."""
    spec = PARAMETER_SPECS.get(name)
    if spec is None:
        raise SimConfigError(name, value, 'unknown parameter')
    default = spec.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise SimConfigError(name, value, 'must be a bool')
        return value
    if isinstance(default, list):
        values = list(value) if isinstance(value, (list, tuple)) else None
        if values is None or len(values) != _LENGTHS[name]:
            raise SimConfigError(name, value, f'needs {_LENGTHS[name]} numbers')
        for v in values:
            _check_number(name, v, spec.bounds, spec.high_open)
        return [float(v) for v in values]
    if isinstance(default, str):
        if not isinstance(value, str):
            raise SimConfigError(name, value, 'must be a string')
        if spec.choices is not None and value not in spec.choices:
            raise SimConfigError(name, value, f'must be one of {spec.choices}')
        return value
    if isinstance(default, int) and (not isinstance(value, int) or isinstance(value, bool)):
        raise SimConfigError(name, value, 'must be an integer')
    _check_number(name, value, spec.bounds, spec.high_open)
    if name in _SETS and value not in _SETS[name]:
        raise SimConfigError(name, value, f'must be one of {_SETS[name]}')
    return value


def _check_number(name: str, value: object, bounds: tuple[float, float] | None,
                  high_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SimConfigError(name, value, 'must be a number')
    if not math.isfinite(value):
        raise SimConfigError(name, value, 'must be finite')
    if bounds is None:
        return
    if high_open and not bounds[0] <= value < bounds[1]:
        raise SimConfigError(name, value, f'must be in [{bounds[0]}, {bounds[1]})')
    if not bounds[0] <= value <= bounds[1]:
        raise SimConfigError(name, value, f'must be in [{bounds[0]}, {bounds[1]}]')


def side_wall_of(value: str) -> str | None:
    """``dem.side_wall`` with 'none' as None (the node's log line names a wall or none)."""
    return None if SideWall.parse(value) is SideWall.NONE else value
