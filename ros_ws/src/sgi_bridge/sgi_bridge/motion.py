"""Motion sources: what the intruder's body does, fed to the MPU-6050 model.

A :class:`MotionSource` maps time since the release to the IMU's true inputs. Body frame
as in the firmware contract: ``z`` the cylinder axis toward the camera, ``y`` up and ``x``
right when hanging in the holder; rotation ``theta`` about ``z``, counter-clockwise
positive. At rest the accelerometer reads the specific force ``+1 g`` along ``y``.

These are SCRIPTED stand-ins for the experiment (paper Phys. Fluids 36, 033345: about 40 deg
of counter-clockwise rotation for two ballast units), not granular physics; the DEM
simulation plugs in through the same protocol.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from typing import Protocol, runtime_checkable

import numpy as np
from sgi_common.firmware.mpu6050 import STANDARD_GRAVITY_M_S2

from sgi_bridge.errors import ConfigValueError

Vector3 = tuple[float, float, float]


@runtime_checkable
class MotionSource(Protocol):
    """The intruder's motion, sampled at times relative to the release."""

    def sample(self, t_s: float | None) -> tuple[Vector3, Vector3]:
        """(angular velocity rad/s, specific force m/s^2), both in the body frame.

        ``t_s`` is seconds since the release; ``None`` or negative means hanging at rest.
        Calls come with non-decreasing ``t_s`` between two :meth:`on_release` calls.
        """
        ...

    def on_release(self, t_host_s: float) -> None:
        """The magnet opened at host time ``t_host_s`` (s); the next samples start at t = 0."""
        ...

    def on_pump(self, duty: float, t_s: float | None) -> None:
        """The pump duty changed to ``duty`` (0..1) at ``t_s`` (None: before any release)."""
        ...


def gravity_specific_force(theta_rad: float, g_m_s2: float = STANDARD_GRAVITY_M_S2) -> Vector3:
    """Specific force of a body at rest rotated by ``theta_rad`` about z (CCW), body frame.

    World "up" seen from a body rotated by theta is (sin theta, cos theta, 0).
    """
    return (g_m_s2 * math.sin(theta_rad), g_m_s2 * math.cos(theta_rad), 0.0)


class AtRest:
    """Hanging still forever: zero rotation, +1 g on y."""

    def __init__(self, g_m_s2: float = STANDARD_GRAVITY_M_S2) -> None:
        self._at_rest = ((0.0, 0.0, 0.0), gravity_specific_force(0.0, g_m_s2))

    def sample(self, t_s: float | None) -> tuple[Vector3, Vector3]:
        return self._at_rest

    def on_release(self, t_host_s: float) -> None:
        return None

    def on_pump(self, duty: float, t_s: float | None) -> None:
        return None


class ScriptedRotation:
    """The paper's passive rotation, scripted: omega_z(t) = A sin(pi t / T) for 0 <= t <= T.

    ``A = total_rotation_deg * pi / (2 T)`` so the rotation adds up to ``total_rotation_deg``
    (defaults: T = 0.6 s, 40 deg, A ~ 104.7 deg/s, crossing 70 deg/s at t ~ 0.14 s like the
    paper's t0 ~ 0.15 s). After T the intruder is at rest, rotated.

    With ``reactive=True`` a pump turned on at t_p makes omega decay from its value at t_p
    toward zero with time constant ``decay_time_s``: a trial with the bladder ends with a
    smaller rotation. This is a stand-in for the bladder's effect, NOT a physical model; the
    translational deceleration in the bed is ignored (the accelerometer sees gravity only).
    """

    def __init__(self, period_s: float = 0.6, total_rotation_deg: float = 40.0,
                 reactive: bool = False, decay_time_s: float = 0.05,
                 g_m_s2: float = STANDARD_GRAVITY_M_S2) -> None:
        for name, value in (('period_s', period_s), ('decay_time_s', decay_time_s),
                            ('g_m_s2', g_m_s2)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigValueError(name, value, 'must be a finite value > 0')
        if not math.isfinite(total_rotation_deg):
            raise ConfigValueError('total_rotation_deg', total_rotation_deg, 'must be finite')
        self.period_s = float(period_s)
        self.total_rotation_rad = math.radians(total_rotation_deg)
        self.amplitude_rad_s = self.total_rotation_rad * math.pi / (2.0 * self.period_s)
        self.reactive = reactive
        self.decay_time_s = float(decay_time_s)
        self.g_m_s2 = float(g_m_s2)
        self._pump_on_t_s: float | None = None
        self._pump_on = False

    @property
    def amplitude_dps(self) -> float:
        """Peak angular velocity A, deg/s."""
        return math.degrees(self.amplitude_rad_s)

    def passive_omega_rad_s(self, t_s: float) -> float:
        """omega_z of the passive profile at ``t_s`` (s since release), rad/s."""
        if t_s < 0.0 or t_s > self.period_s:
            return 0.0
        return self.amplitude_rad_s * math.sin(math.pi * t_s / self.period_s)

    def passive_theta_rad(self, t_s: float) -> float:
        """Rotation of the passive profile at ``t_s``, rad (CCW positive)."""
        t = min(max(t_s, 0.0), self.period_s)
        return self.total_rotation_rad * 0.5 * (1.0 - math.cos(math.pi * t / self.period_s))

    def first_time_above(self, omega_dps: float) -> float | None:
        """First t (s) where the passive |omega_z| reaches ``omega_dps``; None if never."""
        if omega_dps > self.amplitude_dps:
            return None
        return self.period_s / math.pi * math.asin(max(omega_dps, 0.0) / self.amplitude_dps)

    def omega_theta(self, t_s: float) -> tuple[float, float]:
        """(omega_z rad/s, theta rad) at ``t_s``, including the reactive decay if any."""
        t_p = self._pump_on_t_s
        if not self.reactive or t_p is None or t_s < t_p:
            return self.passive_omega_rad_s(t_s), self.passive_theta_rad(t_s)
        omega_p = self.passive_omega_rad_s(t_p)
        decay = math.exp(-(t_s - t_p) / self.decay_time_s)
        theta = self.passive_theta_rad(t_p) + omega_p * self.decay_time_s * (1.0 - decay)
        return omega_p * decay, theta

    def sample(self, t_s: float | None) -> tuple[Vector3, Vector3]:
        if t_s is None or t_s < 0.0:
            return (0.0, 0.0, 0.0), gravity_specific_force(0.0, self.g_m_s2)
        omega, theta = self.omega_theta(t_s)
        return (0.0, 0.0, omega), gravity_specific_force(theta, self.g_m_s2)

    def on_release(self, t_host_s: float) -> None:
        # A new drop: forget when the pump came on last time, and that it runs: the caller
        # re-announces a pump that is still running with on_pump(duty, 0.0) right after
        # this. Keeping ``_pump_on`` here made that re-announce a no-op, so a pump switched
        # on before the release (mode "on") never acted on the fall.
        self._pump_on_t_s = None
        self._pump_on = False

    def on_pump(self, duty: float, t_s: float | None) -> None:
        on = duty > 0.0
        if on and not self._pump_on and self._pump_on_t_s is None:
            self._pump_on_t_s = 0.0 if t_s is None else max(t_s, 0.0)
        self._pump_on = on


class ProfileFromArrays:
    """omega_z(t) from a table (linear interpolation), theta by trapezoidal integration.

    ``t_s`` strictly increasing (s since release), ``omega_z_rad_s`` the same length. Before
    ``t_s[0]`` and after ``t_s[-1]`` the body is still (omega 0) at the end-point angle.
    The pump has no effect (the table is the whole truth).
    """

    def __init__(self, t_s: Sequence[float], omega_z_rad_s: Sequence[float],
                 g_m_s2: float = STANDARD_GRAVITY_M_S2) -> None:
        t = np.asarray(t_s, dtype=float)
        w = np.asarray(omega_z_rad_s, dtype=float)
        if t.ndim != 1 or t.shape != w.shape or len(t) < 2:
            raise ConfigValueError('t_s/omega_z_rad_s', (t.shape, w.shape),
                                   'need two 1-D arrays of equal length >= 2')
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
            raise ConfigValueError('t_s/omega_z_rad_s', 'non-finite', 'values must be finite')
        if np.any(np.diff(t) <= 0):
            raise ConfigValueError('t_s', t[:5].tolist(), 'must be strictly increasing')
        self._t = t
        self._w = w
        self._theta = np.concatenate([[0.0], np.cumsum(np.diff(t) * (w[1:] + w[:-1]) / 2.0)])
        self.g_m_s2 = float(g_m_s2)

    def omega_theta(self, t_s: float) -> tuple[float, float]:
        """(omega_z rad/s, theta rad) at ``t_s``."""
        t, w = self._t, self._w
        if t_s <= t[0]:
            return 0.0, 0.0
        if t_s >= t[-1]:
            return 0.0, float(self._theta[-1])
        i = int(np.searchsorted(t, t_s, side='right')) - 1
        frac = (t_s - t[i]) / (t[i + 1] - t[i])
        omega = w[i] + frac * (w[i + 1] - w[i])
        theta = self._theta[i] + (t_s - t[i]) * (w[i] + omega) / 2.0
        return float(omega), float(theta)

    def sample(self, t_s: float | None) -> tuple[Vector3, Vector3]:
        if t_s is None or t_s < 0.0:
            return (0.0, 0.0, 0.0), gravity_specific_force(0.0, self.g_m_s2)
        omega, theta = self.omega_theta(t_s)
        return (0.0, 0.0, omega), gravity_specific_force(theta, self.g_m_s2)

    def on_release(self, t_host_s: float) -> None:
        return None

    def on_pump(self, duty: float, t_s: float | None) -> None:
        return None


def make_motion(name: str) -> MotionSource:
    """The CLI's ``--motion`` choices: ``rest``, ``scripted``, ``scripted-reactive``."""
    if name == 'rest':
        return AtRest()
    if name == 'scripted':
        return ScriptedRotation()
    if name == 'scripted-reactive':
        return ScriptedRotation(reactive=True)
    raise ConfigValueError('motion', name, 'expected rest, scripted or scripted-reactive')
