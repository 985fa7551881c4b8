"""MPU-6050 measurement model: true motion (SI, body frame) -> int16 counts.

Used by the intruder emulator and by the simulation's IMU model. Sensitivities follow the
firmware contract (= datasheet table); noise follows the datasheet's rate noise density
(gyro 0.005 deg/s/sqrt(Hz), accelerometer 400 ug/sqrt(Hz)) over a bandwidth of about half
the output rate (the digital low-pass filter is set near Nyquist).
"""

from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np

from sgi_common.firmware.errors import FirmwareValueError
from sgi_common.firmware.wire import (
    ACCEL_LSB_PER_G,
    GYRO_LSB_PER_DPS,
    INT16_MAX,
    INT16_MIN,
    RATES_HZ,
)

STANDARD_GRAVITY_M_S2 = 9.80665
GYRO_NOISE_DENSITY_DPS_RTHZ = 0.005
ACCEL_NOISE_DENSITY_G_RTHZ = 400e-6


def noise_bandwidth_hz(rate_hz: float) -> float:
    """Equivalent noise bandwidth assumed for an output rate, Hz (rate / 2)."""
    return rate_hz / 2.0


def imu_noise_rms(rate_hz: float) -> tuple[float, float]:
    """White-noise RMS per axis at ``rate_hz``: (gyro deg/s, accelerometer g)."""
    root_bw = math.sqrt(noise_bandwidth_hz(rate_hz))
    return GYRO_NOISE_DENSITY_DPS_RTHZ * root_bw, ACCEL_NOISE_DENSITY_G_RTHZ * root_bw


def imu_noise_variances(rate_hz: float) -> tuple[float, float]:
    """Per-axis noise variances in SI at ``rate_hz``: ((rad/s)^2, (m/s^2)^2).

    For ``sensor_msgs/Imu`` covariance diagonals; quantization (1 LSB^2 / 12) is not included.
    """
    gyro_dps, accel_g = imu_noise_rms(rate_hz)
    return (math.radians(gyro_dps) ** 2, (accel_g * STANDARD_GRAVITY_M_S2) ** 2)


def _vector3(name: str, value: Sequence[float]) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise FirmwareValueError(name, value, 'expected three finite numbers')
    return array


class Mpu6050Model:
    """Converts true angular velocity and specific force into MPU-6050 counts.

    ``gyro_bias_dps`` and ``accel_bias_g`` are the sensor's own offsets (what a calibration
    removes). With ``noise=False`` the output is the deterministic quantized value.
    """

    def __init__(self, rate_hz: int, gyro_fs_dps: int, accel_fs_g: int,
                 rng: np.random.Generator,
                 gyro_bias_dps: Sequence[float] = (0.0, 0.0, 0.0),
                 accel_bias_g: Sequence[float] = (0.0, 0.0, 0.0), noise: bool = True) -> None:
        if rate_hz not in RATES_HZ:
            raise FirmwareValueError('rate_hz', rate_hz, f'must be one of {RATES_HZ}')
        if gyro_fs_dps not in GYRO_LSB_PER_DPS:
            raise FirmwareValueError('gyro_fs_dps', gyro_fs_dps,
                                     f'must be one of {tuple(GYRO_LSB_PER_DPS)}')
        if accel_fs_g not in ACCEL_LSB_PER_G:
            raise FirmwareValueError('accel_fs_g', accel_fs_g,
                                     f'must be one of {tuple(ACCEL_LSB_PER_G)}')
        self.rate_hz = rate_hz
        self.gyro_fs_dps = gyro_fs_dps
        self.accel_fs_g = accel_fs_g
        self.gyro_lsb_per_dps = GYRO_LSB_PER_DPS[gyro_fs_dps]
        self.accel_lsb_per_g = ACCEL_LSB_PER_G[accel_fs_g]
        self.gyro_bias_dps = _vector3('gyro_bias_dps', gyro_bias_dps)
        self.accel_bias_g = _vector3('accel_bias_g', accel_bias_g)
        self.noise = noise
        self.gyro_noise_dps_rms, self.accel_noise_g_rms = imu_noise_rms(rate_hz)
        self._rng = rng
        # Counts per SI unit, so one multiply converts a whole batch.
        self._gyro_counts_per_rad_s = self.gyro_lsb_per_dps * 180.0 / math.pi
        self._accel_counts_per_m_s2 = self.accel_lsb_per_g / STANDARD_GRAVITY_M_S2
        self._gyro_bias_list = [float(v) for v in self.gyro_bias_dps]
        self._accel_bias_list = [float(v) for v in self.accel_bias_g]
        self._noise_block: list[list[float]] = []
        self._noise_next = 0

    def counts(self, omega_body_rad_s: Sequence[float], specific_force_body_m_s2: Sequence[float]
               ) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """One reading: ((ax, ay, az), (gx, gy, gz)) int16 counts, bias and noise included."""
        # Plain floats: ~10x cheaper than numpy for three values, and the emulator calls this
        # once per sample at up to 1 kHz.
        g_lsb = self.gyro_lsb_per_dps
        a_lsb = self.accel_lsb_per_g
        gyro = [w * self._gyro_counts_per_rad_s + b * g_lsb
                for w, b in zip(omega_body_rad_s, self._gyro_bias_list, strict=True)]
        accel = [f * self._accel_counts_per_m_s2 + b * a_lsb
                 for f, b in zip(specific_force_body_m_s2, self._accel_bias_list, strict=True)]
        if self.noise:
            draw = self._next_noise()
            g_sd = self.gyro_noise_dps_rms * g_lsb
            a_sd = self.accel_noise_g_rms * a_lsb
            accel = [v + d * a_sd for v, d in zip(accel, draw[:3], strict=True)]
            gyro = [v + d * g_sd for v, d in zip(gyro, draw[3:], strict=True)]
        a = tuple(_to_int16(v) for v in accel)
        g = tuple(_to_int16(v) for v in gyro)
        return a, g  # type: ignore[return-value]

    def counts_batch(self, omega_body_rad_s: np.ndarray, specific_force_body_m_s2: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Vectorized :meth:`counts` over rows: (N, 3) inputs -> (accel, gyro) (N, 3) int32."""
        omega = np.asarray(omega_body_rad_s, dtype=float).reshape(-1, 3)
        force = np.asarray(specific_force_body_m_s2, dtype=float).reshape(-1, 3)
        gyro = omega * self._gyro_counts_per_rad_s + self.gyro_bias_dps * self.gyro_lsb_per_dps
        accel = force * self._accel_counts_per_m_s2 + self.accel_bias_g * self.accel_lsb_per_g
        if self.noise:
            gyro = gyro + self._rng.standard_normal(gyro.shape) * (
                self.gyro_noise_dps_rms * self.gyro_lsb_per_dps)
            accel = accel + self._rng.standard_normal(accel.shape) * (
                self.accel_noise_g_rms * self.accel_lsb_per_g)
        return (np.clip(np.rint(accel), INT16_MIN, INT16_MAX).astype(np.int32),
                np.clip(np.rint(gyro), INT16_MIN, INT16_MAX).astype(np.int32))

    def _next_noise(self) -> list[float]:
        # Draw normal deviates in blocks: one generator call per 1024 samples, not per sample.
        if self._noise_next >= len(self._noise_block):
            self._noise_block = self._rng.standard_normal((1024, 6)).tolist()
            self._noise_next = 0
        row = self._noise_block[self._noise_next]
        self._noise_next += 1
        return row


def _to_int16(value: float) -> int:
    """Round half to even (as numpy's rint) and saturate like the sensor's registers."""
    if value >= INT16_MAX:
        return INT16_MAX
    if value <= INT16_MIN or value != value:  # NaN only from non-finite inputs
        return INT16_MIN
    return round(value)
