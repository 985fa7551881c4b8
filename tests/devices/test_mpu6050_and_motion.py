"""MPU-6050 model (scale, quantization, saturation, datasheet noise) and motion sources."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sgi_bridge.errors import ConfigValueError
from sgi_bridge.motion import AtRest, ProfileFromArrays, ScriptedRotation, make_motion
from sgi_common.firmware.errors import FirmwareValueError
from sgi_common.firmware.mpu6050 import (
    STANDARD_GRAVITY_M_S2,
    Mpu6050Model,
    imu_noise_rms,
    imu_noise_variances,
)

G = STANDARD_GRAVITY_M_S2


def _model(noise: bool = False, **kwargs) -> Mpu6050Model:
    return Mpu6050Model(kwargs.pop('rate_hz', 500), kwargs.pop('gyro_fs_dps', 500),
                        kwargs.pop('accel_fs_g', 4), np.random.default_rng(11), noise=noise,
                        **kwargs)


def test_scale_and_quantization_follow_the_contract_table():
    model = _model()
    accel, gyro = model.counts((0.0, 0.0, math.radians(100.0)), (0.0, G, 0.0))
    assert accel == (0, 8192, 0)
    assert gyro == (0, 0, 6550)
    # 12.4 and 12.6 counts round to the nearest count.
    lo = math.radians(12.4 / 65.5)
    hi = math.radians(12.6 / 65.5)
    assert model.counts((lo, -lo, hi), (0.0, 0.0, 0.0))[1] == (12, -12, 13)
    for fs, lsb in ((250, 131.0), (1000, 32.8), (2000, 16.4)):
        assert _model(gyro_fs_dps=fs).counts((0, 0, math.radians(10.0)), (0, 0, 0))[1][2] == \
            round(10.0 * lsb)


def test_saturation_at_int16_limits():
    model = _model()
    accel, gyro = model.counts((math.radians(900.0), math.radians(-900.0), 0.0),
                               (5 * G, -5 * G, 0.0))
    assert gyro[:2] == (32767, -32768) and accel[:2] == (32767, -32768)
    batch_accel, batch_gyro = model.counts_batch(np.array([[50.0, -50.0, 0.0]]),
                                                 np.array([[100.0, -100.0, 0.0]]))
    assert batch_gyro.tolist() == [[32767, -32768, 0]]
    assert batch_accel.tolist() == [[32767, -32768, 0]]


def test_bias_is_added_in_counts():
    model = _model(gyro_bias_dps=(1.0, -2.0, 0.5), accel_bias_g=(0.01, 0.0, -0.02))
    accel, gyro = model.counts((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert gyro == (66, -131, 33)  # 65.5, -131, 32.75 rounded half to even
    assert accel == (82, 0, -164)


@pytest.mark.parametrize('rate_hz', [100, 500, 1000])
def test_noise_rms_matches_the_datasheet_density(rate_hz):
    model = _model(noise=True, rate_hz=rate_hz, gyro_fs_dps=250, accel_fs_g=2)
    n = 20_000
    omega = np.zeros((n, 3))
    force = np.tile([0.0, G, 0.0], (n, 1))
    accel, gyro = model.counts_batch(omega, force)
    gyro_dps_rms = gyro.std(axis=0) / 131.0
    accel_g_rms = accel.std(axis=0) / 16384.0
    expected_gyro, expected_accel = imu_noise_rms(rate_hz)
    assert expected_gyro == pytest.approx(0.005 * math.sqrt(rate_hz / 2))
    # 20000 samples: the std's relative standard error is 0.5 %; quantization adds < 0.5 %.
    np.testing.assert_allclose(gyro_dps_rms, expected_gyro, rtol=0.03)
    np.testing.assert_allclose(accel_g_rms, expected_accel, rtol=0.03)
    # The SI variances the bridge puts in its covariances agree with the output.
    gyro_var, accel_var = imu_noise_variances(rate_hz)
    measured_gyro_var = np.var(np.radians(gyro / 131.0), axis=0)
    measured_accel_var = np.var(accel / 16384.0 * G, axis=0)
    np.testing.assert_allclose(measured_gyro_var, gyro_var, rtol=0.07)
    np.testing.assert_allclose(measured_accel_var, accel_var, rtol=0.07)


def test_single_sample_path_has_the_same_noise():
    model = _model(noise=True, rate_hz=1000)
    gyro = np.array([model.counts((0, 0, 0), (0, G, 0))[1] for _ in range(6000)])
    assert gyro.std(axis=0) / 65.5 == pytest.approx([model.gyro_noise_dps_rms] * 3, rel=0.05)
    assert np.abs(gyro.mean(axis=0)).max() < 0.5


def test_bad_configuration_names_the_value():
    # The sensor model lives with the firmware models: its own value error.
    with pytest.raises(FirmwareValueError, match='rate_hz=300'):
        _model(rate_hz=300)
    with pytest.raises(FirmwareValueError, match='gyro_fs_dps=300'):
        _model(gyro_fs_dps=300)
    with pytest.raises(FirmwareValueError, match='gyro_bias_dps'):
        _model(gyro_bias_dps=(1.0, float('nan'), 0.0))
    with pytest.raises(ConfigValueError, match='motion=.spin.'):
        make_motion('spin')


def _integrate(source, t_end: float, dt: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, t_end, dt)
    omega = np.array([source.sample(ti)[0][2] for ti in t])
    return t, omega


def test_scripted_rotation_matches_the_paper_numbers():
    profile = ScriptedRotation()
    assert profile.amplitude_dps == pytest.approx(40 * math.pi / 1.2)
    t, omega = _integrate(profile, 1.0)
    total_deg = math.degrees(np.trapezoid(omega, t))
    assert total_deg == pytest.approx(40.0, abs=0.05)
    first = t[np.argmax(np.degrees(omega) >= 70.0)]
    assert 0.13 < first < 0.15  # the paper's t0 ~ 0.15 s
    assert first == pytest.approx(profile.first_time_above(70.0), abs=2e-4)
    assert profile.first_time_above(200.0) is None
    # Gravity follows theta: +1 g on y at rest, rotated by 40 deg at the end, |f| = g.
    assert profile.sample(None) == ((0.0, 0.0, 0.0), (0.0, G, 0.0))
    assert profile.sample(-1.0)[1] == (0.0, G, 0.0)
    omega_end, force_end = profile.sample(0.9)
    assert omega_end == (0.0, 0.0, 0.0)
    assert force_end[0] == pytest.approx(G * math.sin(math.radians(40.0)))
    assert force_end[1] == pytest.approx(G * math.cos(math.radians(40.0)))
    assert math.hypot(*force_end) == pytest.approx(G)


def test_reactive_rotation_decays_after_the_pump_and_ends_smaller():
    profile = ScriptedRotation(reactive=True, decay_time_s=0.05)
    profile.on_release(0.0)
    t_on = profile.first_time_above(70.0)
    profile.on_pump(1.0, t_on)
    omega_on = profile.omega_theta(t_on)[0]
    assert profile.omega_theta(t_on + 0.05)[0] == pytest.approx(omega_on / math.e)
    t, omega = _integrate(profile, 1.0)
    total_deg = math.degrees(np.trapezoid(omega, t))
    assert total_deg < 20.0
    assert math.degrees(profile.omega_theta(1.0)[1]) == pytest.approx(total_deg, abs=0.05)
    # A new release forgets the old pump time.
    profile.on_release(10.0)
    assert profile.omega_theta(0.3)[0] == pytest.approx(profile.passive_omega_rad_s(0.3))
    passive = ScriptedRotation(reactive=False)
    passive.on_pump(1.0, 0.1)
    assert passive.omega_theta(0.3)[0] == pytest.approx(passive.passive_omega_rad_s(0.3))


def test_reactive_rotation_with_the_pump_on_before_the_release():
    """Mode "on": the pump runs from before the release; the caller re-announces it at the
    release (on_pump(duty, 0.0), as the emulator and the sim plant do): it acts from t = 0."""
    profile = ScriptedRotation(reactive=True, decay_time_s=0.05)
    profile.on_pump(1.0, None)
    profile.on_release(0.0)
    profile.on_pump(1.0, 0.0)
    t, omega = _integrate(profile, 1.0)
    passive_deg = math.degrees(profile.passive_theta_rad(profile.period_s))
    assert math.degrees(np.trapezoid(omega, t)) < 0.5 * passive_deg
    # Without the re-announce a new release is passive (the pump history is forgotten).
    profile.on_release(10.0)
    assert profile.omega_theta(0.3)[0] == pytest.approx(profile.passive_omega_rad_s(0.3))


def test_profile_from_arrays_interpolates_and_integrates():
    t = np.linspace(0.0, 0.5, 51)
    w = np.full_like(t, 2.0)
    profile = ProfileFromArrays(t, w)
    assert profile.sample(0.25)[0][2] == pytest.approx(2.0)
    assert profile.omega_theta(0.25)[1] == pytest.approx(0.5)
    assert profile.omega_theta(0.8) == pytest.approx((0.0, 1.0))
    assert profile.sample(None)[1] == (0.0, G, 0.0)
    ramp = ProfileFromArrays([0.0, 1.0], [0.0, 1.0])
    assert ramp.omega_theta(0.5) == pytest.approx((0.5, 0.125))
    with pytest.raises(ConfigValueError, match='strictly increasing'):
        ProfileFromArrays([0.0, 0.0, 1.0], [1.0, 1.0, 1.0])


def test_at_rest_reads_one_g_up():
    assert AtRest().sample(0.5) == ((0.0, 0.0, 0.0), (0.0, G, 0.0))
