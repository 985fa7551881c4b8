"""What the intruder's MPU-6050 measures, from the rigid-body motion of the intruder.

Frames (docs/interfaces.md): ``sgi_cell`` has x right, y up, z toward the camera; the body
frame ``sgi_imu`` is ``sgi_cell`` rotated by the intruder's angle theta about z (at theta = 0
the intruder hangs in the holder with the board's y up). The motion is planar, so the gyro
reads (0, 0, omega) and the accelerometer reads the specific force at the SENSOR, which sits
at ``offset_body_m`` from the centre of mass (CoM)::

    a_sensor = a_cm + alpha x r + omega x (omega x r)          (world frame, r = R(theta) r_b)
             = a_cm + alpha (-r_y, r_x) - omega^2 (r_x, r_y)  (planar)
    f        = a_sensor - g,  g = (0, -9.80665) m/s^2        (specific force: +1 g up at rest)
    f_body   = R(theta)^T f

The counts (scale, datasheet noise, bias, rounding, int16 saturation) are
:class:`sgi_common.firmware.mpu6050.Mpu6050Model`, the same model the device emulator uses, so
the simulated and emulated boards cannot disagree on the sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from sgi_sim.sim_errors import SimConfigError

STANDARD_GRAVITY_M_S2 = 9.80665
RATES_HZ = (100, 200, 250, 500, 1000)
GYRO_FS_DPS = (250, 500, 1000, 2000)
ACCEL_FS_G = (2, 4, 8, 16)


@dataclass(frozen=True, slots=True)
class RigidBodySample:
    """Planar rigid-body kinematics of the intruder's CoM at one instant (SI, ``sgi_cell``).

    ``ax_m_s2, ay_m_s2`` and ``alpha_rad_s2`` are the CoM's linear and the body's angular
    acceleration; the sim node gives their mean over the last sample interval (velocity
    difference / period), which is what an accelerometer with a low-pass filter at about the
    sample rate sees, and is robust against the DEM's contact-scale force spikes.
    """

    theta_rad: float
    omega_rad_s: float
    alpha_rad_s2: float
    ax_m_s2: float
    ay_m_s2: float


@dataclass(frozen=True, slots=True)
class ImuModelConfig:
    """MPU-6050 configuration and mounting.

    ``offset_body_m``: position of the sensor relative to the CoM in the body frame (m).
    ``gyro_bias_dps`` / ``accel_bias_g``: the sensor's own constant bias (body axes).
    """

    rate_hz: int = 500
    gyro_fs_dps: int = 500
    accel_fs_g: int = 4
    offset_body_m: tuple[float, float] = (0.0, -0.02)
    gyro_bias_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: bool = True

    def validate(self) -> ImuModelConfig:
        if self.rate_hz not in RATES_HZ:
            raise SimConfigError('imu.rate_hz', self.rate_hz, f'must be one of {RATES_HZ}')
        if self.gyro_fs_dps not in GYRO_FS_DPS:
            raise SimConfigError('imu.gyro_fs_dps', self.gyro_fs_dps,
                                 f'must be one of {GYRO_FS_DPS}')
        if self.accel_fs_g not in ACCEL_FS_G:
            raise SimConfigError('imu.accel_fs_g', self.accel_fs_g,
                                 f'must be one of {ACCEL_FS_G}')
        for name, values, count, bound in (
                ('imu.offset_body_m', self.offset_body_m, 2, 0.05),
                ('imu.gyro_bias_dps', self.gyro_bias_dps, 3, 100.0),
                ('imu.accel_bias_g', self.accel_bias_g, 3, 1.0)):
            if len(values) != count:
                raise SimConfigError(name, values, f'needs {count} values')
            for value in values:
                if not math.isfinite(value) or abs(value) > bound:
                    raise SimConfigError(name, values, f'each value finite, |v| <= {bound}')
        return self


def specific_force_body(sample: RigidBodySample, offset_body_m: tuple[float, float],
                        gravity_m_s2: float = STANDARD_GRAVITY_M_S2) -> np.ndarray:
    """Specific force (m/s^2, body frame, 3 axes) at a sensor ``offset_body_m`` from the CoM."""
    c, s = math.cos(sample.theta_rad), math.sin(sample.theta_rad)
    rx = c * offset_body_m[0] - s * offset_body_m[1]
    ry = s * offset_body_m[0] + c * offset_body_m[1]
    w2 = sample.omega_rad_s * sample.omega_rad_s
    ax = sample.ax_m_s2 - sample.alpha_rad_s2 * ry - w2 * rx
    ay = sample.ay_m_s2 + sample.alpha_rad_s2 * rx - w2 * ry
    fx, fy = ax, ay + gravity_m_s2
    return np.array([c * fx + s * fy, -s * fx + c * fy, 0.0])


def angular_velocity_body(sample: RigidBodySample) -> np.ndarray:
    """Angular velocity (rad/s, body frame): planar motion turns about z only."""
    return np.array([0.0, 0.0, sample.omega_rad_s])


class ImuModel:
    """Kinematics -> the MPU-6050's int16 counts (ax, ay, az, gx, gy, gz), as the firmware.

    ``rng`` drives the noise; the same seed gives the same counts for the same motion.
    """

    def __init__(self, config: ImuModelConfig, rng: np.random.Generator) -> None:
        from sgi_common.firmware.mpu6050 import Mpu6050Model

        self.config = config.validate()
        self._mpu = Mpu6050Model(
            config.rate_hz, config.gyro_fs_dps, config.accel_fs_g, rng,
            gyro_bias_dps=config.gyro_bias_dps, accel_bias_g=config.accel_bias_g,
            noise=config.noise)

    @property
    def mpu(self):
        """The underlying :class:`~sgi_common.firmware.mpu6050.Mpu6050Model` (scales, noise)."""
        return self._mpu

    def true_si(self, sample: RigidBodySample) -> tuple[np.ndarray, np.ndarray]:
        """(angular velocity rad/s, specific force m/s^2), body frame, without sensor errors."""
        return (angular_velocity_body(sample),
                specific_force_body(sample, self.config.offset_body_m))

    def counts(self, sample: RigidBodySample) -> tuple[int, int, int, int, int, int]:
        """One reading in the firmware's column order ax, ay, az, gx, gy, gz (int16 counts)."""
        omega, force = self.true_si(sample)
        accel, gyro = self._mpu.counts(omega, force)
        return (*accel, *gyro)
