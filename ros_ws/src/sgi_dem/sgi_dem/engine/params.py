"""Contact-law parameters (LAMMPS gran/hertz/history form, SI units) and time-step rules.

Units: Kn, Kt in Pa (the Hertz variant of LAMMPS: F = sqrt(delta R*) Kn delta is N);
gamma_n, gamma_t in 1/(m s) (m_eff gamma sqrt(delta R*) v is N); mu dimensionless.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from .errors import EngineConfigError

DAMPING_MODES = ('lammps', 'tsuji')

# Tsuji et al. (1992) polynomial. Verified numerically (docs/DEM_ENGINE.md): it gives the
# restitution e for F = K d^1.5 + sqrt(2) poly(e) sqrt(m K) d^0.25 d', i.e. the
# "alpha/sqrt(2) = poly(e)" convention. With the tangent stiffness k_n = 1.5 K sqrt(d) used
# here, eta = alpha sqrt(m k_n) needs alpha = (2/sqrt(3)) poly(e).
_TSUJI_POLY = (1.2728, -4.2783, 11.087, -22.348, 27.467, -18.022, 4.8218)
_TANGENT_TO_TSUJI = 2.0 / math.sqrt(3.0)


def tsuji_poly(e: float) -> float:
    """The Tsuji (1992) polynomial poly(e) (dimensionless), valid for 0 < e <= 1."""
    return sum(c * e ** k for k, c in enumerate(_TSUJI_POLY))


def tsuji_alpha(e: float) -> float:
    """alpha(e) such that eta_n = alpha sqrt(m_eff k_n), k_n = 1.5 Kn sqrt(R* delta)."""
    return _TANGENT_TO_TSUJI * tsuji_poly(e)


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    value = float(value)
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = '>= 0' if allow_zero else '> 0'
        raise EngineConfigError(f'{name} must be finite and {bound}, got {value!r}')
    return value


@dataclass(frozen=True)
class ContactParams:
    """Hertz contact with tangential history, exactly LAMMPS gran/hertz/history (+ Tsuji mode).

    Defaults are the paper's values (Kn = 3.6e5 Pa, Kt = 5.5e5 Pa, gamma_n = 6.8e6 1/(m s),
    gamma_t = gamma_n / 2, mu = 0.5). Walls and the intruder use the same law.
    """

    kn: float = 3.6e5                 # Pa
    kt: float = 5.5e5                 # Pa
    gamma_n: float = 6.8e6            # 1/(m s)
    gamma_t: float | None = None      # 1/(m s); None -> gamma_n / 2 (LAMMPS default)
    mu: float = 0.5                   # Coulomb coefficient, |F_t| <= mu F_n
    damping_mode: str = 'lammps'      # 'lammps' (gamma_n, gamma_t) or 'tsuji' (restitution)
    restitution: float = 0.5          # used in 'tsuji' mode only
    tangential_damping_ratio: float = 0.5  # tsuji mode: eta_t = ratio * eta_n

    def __post_init__(self) -> None:
        _positive('kn', self.kn)
        _positive('kt', self.kt, allow_zero=True)
        _positive('gamma_n', self.gamma_n, allow_zero=True)
        if self.gamma_t is not None:
            _positive('gamma_t', self.gamma_t, allow_zero=True)
        _positive('mu', self.mu, allow_zero=True)
        if self.damping_mode not in DAMPING_MODES:
            raise EngineConfigError(
                f'damping_mode must be one of {DAMPING_MODES}, got {self.damping_mode!r}')
        e = float(self.restitution)
        if not (math.isfinite(e) and 0.0 < e <= 1.0):
            raise EngineConfigError(f'restitution must be in (0, 1], got {e!r}')
        _positive('tangential_damping_ratio', self.tangential_damping_ratio, allow_zero=True)

    @property
    def gamma_t_value(self) -> float:
        """gamma_t in 1/(m s), resolving the LAMMPS default gamma_n / 2."""
        return self.gamma_n / 2.0 if self.gamma_t is None else float(self.gamma_t)

    @property
    def tsuji_alpha(self) -> float:
        """alpha(e) of the Tsuji mode (dimensionless); 0 for e = 1."""
        return 0.0 if self.restitution >= 1.0 else tsuji_alpha(self.restitution)

    @classmethod
    def from_material(cls, young: float, poisson: float, restitution: float, mu: float,
                      damping_mode: str = 'tsuji', gamma_n: float = 0.0,
                      gamma_t: float | None = None) -> ContactParams:
        """From E (Pa), nu, e, mu: Kn = 4G/(3(1-nu)), Kt = 4G/(2-nu), G = E/(2(1+nu)).

        (Zhang & Makse; the LAMMPS manual's older 8G/(2-nu) for Kt was wrong.) In the default
        'tsuji' mode the damping comes from `restitution`; in 'lammps' mode pass gamma_n.
        """
        young = _positive('young', young)
        poisson = float(poisson)
        if not (math.isfinite(poisson) and -1.0 < poisson < 0.5):
            raise EngineConfigError(f'poisson must be in (-1, 0.5), got {poisson!r}')
        shear = young / (2.0 * (1.0 + poisson))
        return cls(kn=4.0 * shear / (3.0 * (1.0 - poisson)), kt=4.0 * shear / (2.0 - poisson),
                   gamma_n=gamma_n, gamma_t=gamma_t, mu=mu, damping_mode=damping_mode,
                   restitution=restitution)

    def with_(self, **changes) -> ContactParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


# ---------------------------------------------------------------- Hertz time scales

def hertz_max_overlap(params: ContactParams, m_eff: float, r_eff: float, v: float) -> float:
    """Undamped maximum overlap (m) for F = Kn sqrt(R*) d^1.5 at approach speed v (m/s)."""
    k = params.kn * math.sqrt(r_eff)
    return (5.0 * m_eff * v * v / (4.0 * k)) ** 0.4


def hertz_contact_time(params: ContactParams, m_eff: float, r_eff: float, v: float) -> float:
    """Undamped Hertz contact duration (s): 2.9432 d_max / v (Johnson, Contact Mechanics)."""
    return 2.943_17 * hertz_max_overlap(params, m_eff, r_eff, v) / v


def rayleigh_time(params: ContactParams, radius: float, density: float) -> float:
    """Rayleigh time (s) pi r sqrt(rho/G)/(0.1631 nu + 0.8766), with nu, G from Kn and Kt.

    nu and G are inverted from Kn = 4G/(3(1-nu)), Kt = 4G/(2-nu); nu is clipped to [0, 0.49]
    (the paper's Kt/Kn = 1.53 gives nu ~ -0.04).
    """
    ratio = params.kt / params.kn if params.kt > 0 else 2.0 / 7.0
    # Kt/Kn = 3(1-nu)/(2-nu) -> nu = (3 - 2 ratio)/(3 - ratio)
    nu = min(max((3.0 - 2.0 * ratio) / (3.0 - ratio), 0.0), 0.49)
    shear = 0.75 * params.kn * (1.0 - nu)
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * nu + 0.8766)


V_REF = 0.5          # m/s, reference impact speed for the contact time (see DEM_ENGINE.md)
DT_SAFETY = 1.0 / 25.0   # dt = DT_SAFETY * t_c(v_ref) of the fastest binary contact
RAYLEIGH_FRACTION = 0.2  # and dt <= RAYLEIGH_FRACTION * t_R


def _stiffest_pair(radius: np.ndarray, mass: np.ndarray) -> tuple[float, float]:
    """(m_eff, R*) of the equal-pair contact with the shortest contact time."""
    radius = np.asarray(radius, dtype=float)
    mass = np.asarray(mass, dtype=float)
    # t_c ~ (m_eff^2 / R*)^(1/5) for a given v: pick the grain minimising m^2 / r.
    i = int(np.argmin(mass * mass / radius))
    return 0.5 * float(mass[i]), 0.5 * float(radius[i])


def critical_dt(params: ContactParams, grains, v_ref: float = V_REF,
                coordination: int = 6) -> float:
    """Stability limit (s) of velocity Verlet for the stiffest grain in a dense packing.

    2 / omega_max with omega_max^2 = (coordination / 2) k_tan / m_eff: k_tan = 1.5 Kn
    sqrt(R* d_max) is the tangent stiffness of the lightest equal pair at the undamped
    maximum overlap of an impact at v_ref, and a grain held by `coordination` such contacts
    (6: the 2-D close packing; Otsubo et al. 2017: CN_max matters) is sqrt(CN/2) stiffer than
    one binary contact. Measured: a dense 2-D bed of 1 mm EPS grains hit at 0.5 m/s runs at
    0.9x this value and blows up (energy guard) at 1.2x (tests/sim_engine/test_hard_cases.py).
    """
    m_eff, r_eff = _stiffest_pair(grains.radius, grains.mass)
    d_max = hertz_max_overlap(params, m_eff, r_eff, v_ref)
    k_tan = 1.5 * params.kn * math.sqrt(r_eff * d_max)
    return 2.0 / math.sqrt(0.5 * coordination * k_tan / m_eff)


def default_dt(params: ContactParams, grains, v_ref: float = V_REF,
               safety: float = DT_SAFETY) -> float:
    """Default dt (s): min(safety * t_c(v_ref), 0.2 t_Rayleigh) over the grains."""
    m_eff, r_eff = _stiffest_pair(grains.radius, grains.mass)
    t_c = hertz_contact_time(params, m_eff, r_eff, v_ref)
    radius = np.asarray(grains.radius, dtype=float)
    mass = np.asarray(grains.mass, dtype=float)
    # density of the equivalent sphere (the scene may use column masses: then rho is larger)
    density = mass / (4.0 / 3.0 * math.pi * radius ** 3)
    i = int(np.argmin(radius * np.sqrt(density)))
    t_r = rayleigh_time(params, float(radius[i]), float(density[i]))
    return min(safety * t_c, RAYLEIGH_FRACTION * t_r)
