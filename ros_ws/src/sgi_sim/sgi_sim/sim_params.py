"""The simulation node's parameters: defaults, units, ranges, choices (no rclpy).

One table (:data:`PARAMETERS`, :class:`sgi_common.params.ParamSpec`) feeds the node's
declarations and descriptors (:func:`sgi_common.ros.parameters.declare`), the check of every
start-up value and every change, ``config/sim_node.yaml`` (a test checks they agree) and
docs/interfaces.md. ``read_only`` marks the parameters read at start only: the node refuses
a change of them with that reason, after the value itself was checked (so a bad value is
refused for what is wrong with it).
"""

from __future__ import annotations

from sgi_common.condition import PlantKind, SideWall
from sgi_common.params import ParamSpec, ParamValueError, by_name, check
from sgi_common.side_wall import GAP_MAX_M
from sgi_dem.ladder import RUNGS

from sgi_sim.sim_errors import SimConfigError

__all__ = ['PARAMETERS', 'PARAMETER_SPECS', 'RUNTIME_PARAMETERS', 'check_value',
           'side_wall_of']

INTERFACES = ('topics', 'http')
SIDE_WALLS = tuple(s.value for s in SideWall)
PLANTS = tuple(k.value for k in PlantKind)
TIME_MODES = ('lockstep', 'free')
ALLOWED_RATES_HZ = (100, 200, 250, 500, 1000)
ALLOWED_GYRO_FS = (250, 500, 1000, 2000)
ALLOWED_ACCEL_FS = (2, 4, 8, 16)
SEED_MAX = 2 ** 31 - 1

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('interface', 'topics', 'topics: play the bridge and release nodes on their '
              'topics/services; http: serve the firmware HTTP contract '
              '(the device emulators) so the real bridge and release nodes run',
              choices=INTERFACES, read_only=True),
    ParamSpec('plant', 'dem', 'dem: the DEM scene (sgi_dem.trial.SimTrial); rom: the '
              'reduced-order model fitted to the DEM (sgi_dem.rom; no side walls); auto: the '
              'cheapest rung of the fidelity ladder whose measured error is within the '
              'auto.tolerance_* values (sgi_dem.ladder; logs its choice and why); scripted: '
              "the bridge's ScriptedRotation(reactive) stand-in (not physics)",
              choices=PLANTS, read_only=True),
    ParamSpec('time_mode', 'lockstep', 'lockstep: the next sample waits for the ack of the '
              'last one on lockstep_ack_topic; free: advance at real_time_factor',
              choices=TIME_MODES, read_only=True),
    ParamSpec('real_time_factor', 1.0, 'sim seconds per wall second when free-running '
              '(also lockstep with no ack publisher); 0 = as fast as possible',
              min_value=0.0, max_value=1000.0),
    ParamSpec('lockstep_ack_topic', 'controller/ack', 'std_msgs/String topic of JSON acks: '
              'the imu/data_raw stamp whose decision is complete and the pump/command count '
              'sent by then', read_only=True),
    ParamSpec('lockstep_timeout_s', 2.0, 'wall seconds to wait for an ack and the pump '
              'commands it counts before advancing anyway (counted as acks_missed)', 's',
              0.001, 600.0),
    ParamSpec('lockstep_wait_for_acker', False, 'lockstep: take no sample at all until a '
              'publisher of lockstep_ack_topic exists (false: free-run at real_time_factor '
              'meanwhile)', read_only=True),
    ParamSpec('actuation_delay_s', 0.005, 'sim seconds from a pump/release command to its '
              'effect on the plant (pump spin-up, relay)', 's', 0.0, 1.0, read_only=True),
    ParamSpec('sim_start_time_s', 1.0, 'sim time of the first sample, s', 's', 0.0, 1.0e6,
              read_only=True),
    ParamSpec('physics_duration_s', 1.0, 'sim seconds after the release the plant is '
              'simulated; afterwards the intruder is held at rest', 's', 0.01, 600.0,
              read_only=True),
    ParamSpec('release_at_s', 0.0, 'sim time at which the sim opens the magnet by itself '
              '(no interlocks; 0 = only on magnet/release)', 's', 0.0, 1.0e6, read_only=True),
    ParamSpec('seed', 0, 'seed of the IMU noise and board ids (the DEM bed: dem.bed_seed)',
              min_value=0, max_value=SEED_MAX, read_only=True),
    ParamSpec('frame_id', 'sgi_imu', 'frame of imu/data_raw', read_only=True),
    ParamSpec('cell_frame_id', 'sgi_cell', 'frame of the ground truth (sim/*)',
              read_only=True),
    ParamSpec('truth_decimation', 1, 'publish sim/* every N-th IMU sample', 'samples', 1,
              1000, read_only=True),
    ParamSpec('imu.rate_hz', 500, 'MPU-6050 output rate, Hz (100, 200, 250, 500, 1000)',
              'Hz', choices=ALLOWED_RATES_HZ, read_only=True),
    ParamSpec('imu.gyro_fs_dps', 500, 'gyro full scale, deg/s (250, 500, 1000, 2000)',
              'deg/s', choices=ALLOWED_GYRO_FS, read_only=True),
    ParamSpec('imu.accel_fs_g', 4, 'accelerometer full scale, g (2, 4, 8, 16)', 'g',
              choices=ALLOWED_ACCEL_FS, read_only=True),
    ParamSpec('imu.offset_from_com_m', [0.0, -0.01], 'sensor position relative to the '
              "intruder's centre of mass, body frame [x, y], m", 'm', -0.05, 0.05,
              length=2, read_only=True),
    ParamSpec('imu.gyro_bias_dps', [0.4, -0.3, 0.6], "the sensor's own gyro bias "
              '[x, y, z], deg/s (what calibrate_gyro removes)', 'deg/s', -50.0, 50.0,
              length=3, read_only=True),
    ParamSpec('imu.accel_bias_g', [0.0, 0.0, 0.0], "the sensor's accelerometer bias, g", 'g',
              -0.5, 0.5, length=3, read_only=True),
    ParamSpec('imu.noise', True, 'datasheet white noise on (false: quantization only)',
              read_only=True),
    ParamSpec('battery_start_v', 8.6, 'battery voltage at start, V', 'V', 5.0, 9.6,
              read_only=True),
    ParamSpec('calibration_samples', 256, 'gyro readings averaged by calibrate_gyro',
              'samples', 16, 2048),
    ParamSpec('autonomous.omega_start_dps', 70.0, 'on-board trigger threshold |gz|, deg/s',
              'deg/s', 0.1, 1999.0),
    ParamSpec('autonomous.duty', 1.0, 'pump duty the on-board mode switches on, 0..1', '',
              0.0, 1.0),
    ParamSpec('autonomous.latch', True, 'on-board mode keeps the pump on once triggered'),
    ParamSpec('autonomous.max_on_ms', 0, 'on-board mode turns the pump it started off after '
              'this long (contract 1.1 max_on_ms, 10..10000; 0: no limit); the controller sets '
              'it at arm', 'ms', 0, 10_000,
              validator=lambda v: None if v == 0 or v >= 10 else 'must be 0 or in 10..10000'),
    ParamSpec('require_magnet_holding', True, 'release interlock: magnet/hold first'),
    ParamSpec('require_imu', True, 'release interlock: IMU samples flowing'),
    ParamSpec('require_gyro_calibration', True, 'release interlock: calibrate_gyro after the '
              'last hold'),
    ParamSpec('require_recording', True, 'release interlock: recorder/status recording'),
    ParamSpec('imu_silence_timeout_s', 0.5, 'release interlock: IMU silent after, s (sim)',
              's', 0.001, 60.0, read_only=True),
    ParamSpec('recorder_status_timeout_s', 3.0, 'release interlock: recorder/status older '
              'than this is stale, s (sim)', 's', 0.001, 600.0, read_only=True),
    ParamSpec('dem.ballast', 2, 'ballast units in the intruder (DEM and ROM plants)', '', 0, 3,
              read_only=True),
    ParamSpec('dem.bed_seed', 0, 'seed of the prepared bed (DEM plant; cached by scene+seed)',
              min_value=0, max_value=SEED_MAX, read_only=True),
    ParamSpec('dem.scene_file', '', 'scene YAML (empty: config/scene_default.yaml; DEM and '
              'ROM plants)', read_only=True),
    ParamSpec('dem.rung', 'default', 'numerics of the DEM plant, a rung of the fidelity '
              'ladder (sgi_dem.ladder.RUNGS; docs/BENCHMARKS.md, section ladder, gives each '
              "one's cost and error)", choices=tuple(RUNGS), read_only=True),
    ParamSpec('auto.tolerance_rotation_deg', 5.0, 'plant auto: largest accepted error of the '
              'final rotation against the reference DEM, deg (0: not constrained)', 'deg', 0.0,
              360.0, read_only=True),
    ParamSpec('auto.tolerance_drift_m', 0.0, 'plant auto: largest accepted error of the '
              'drift, m (0: not constrained)', 'm', 0.0, 1.0, read_only=True),
    ParamSpec('auto.tolerance_depth_m', 0.0, 'plant auto: largest accepted error of the '
              'depth, m (0: not constrained)', 'm', 0.0, 1.0, read_only=True),
    ParamSpec('auto.error_table_file', '', "plant auto: the ladder's error table JSON "
              "(empty: the package's, written by bench/bench_ladder.py)", read_only=True),
    ParamSpec('rom.coefficients_file', '', 'ROM plant: the fitted coefficients JSON (empty: '
              "the package's, written by python -m sgi_dem.rom fit)", read_only=True),
    ParamSpec('dem.side_wall', 'none', 'none: periodic region, intruder at its centre; '
              'left/right: a vertical wall that side (walled region, bladder mirrored away '
              'from the wall; needs a walled bed)', choices=SIDE_WALLS, read_only=True),
    ParamSpec('dem.threads', 1, "the DEM engine's numba threads (bit-identical results for any "
              'count; 2 pays off on idle cores, trials side by side keep 1 each)', '', 1, 64,
              read_only=True),
    ParamSpec('dem.side_wall_gap_m', 0.01, 'rim-to-wall gap at the release, m (with '
              'dem.side_wall left/right)', 'm', 0.0, GAP_MAX_M, max_exclusive=True,
              read_only=True),
    ParamSpec('http.token_file', '', 'path of a file (chmod 600) holding the bearer token '
              'both emulated boards require (http mode); empty: the environment variable '
              'SGI_SIM_TOKEN, if set, else none. Never a parameter value, never logged',
              read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'wall seconds between /diagnostics', 's', 0.05,
              60.0, read_only=True),
)

#: ``{name: spec}`` of :data:`PARAMETERS`.
PARAMETER_SPECS: dict[str, ParamSpec] = by_name(PARAMETERS)
#: The parameters that may change while the node runs (the others are read at start).
RUNTIME_PARAMETERS = frozenset(spec.name for spec in PARAMETERS if not spec.read_only)


def check_value(name: str, value: object) -> object:
    """``value`` as parameter ``name`` accepts it (floats as float), else SimConfigError
    naming the parameter, the value and the reason."""
    spec = PARAMETER_SPECS.get(name)
    if spec is None:
        raise SimConfigError(name, value, 'unknown parameter')
    try:
        return check(spec, value)
    except ParamValueError as error:
        raise SimConfigError(name, value, error.reason) from error


def side_wall_of(value: str) -> str | None:
    """``dem.side_wall`` with 'none' as None (the node's log line names a wall or none)."""
    return None if SideWall.parse(value) is SideWall.NONE else value
