"""The stop_at_rest rung: when the intruder counts as at rest, in a whole trial's loop and in
sim_node's plant wrapper (fed here through the Plant protocol, the seam the DEM sits
behind)."""

from dataclasses import replace

import pytest
from sgi_dem.errors import TrialError
from sgi_dem.trial import RestDetector
from sgi_sim.plant import HoldAfter, PlantState

STILL = dict(vx=1e-3, vy=-1e-3, omega=0.01, bladder_radius_m=0.0)


def test_at_rest_only_after_hold_s_of_stillness_without_a_break():
    rest = RestDetector(hold_s=0.05)
    assert not rest.at_rest(0.30, **STILL)
    assert not rest.at_rest(0.34, **STILL)
    assert not rest.at_rest(0.345, **{**STILL, 'omega': 0.05})  # a twitch restarts it
    assert not rest.at_rest(0.36, **STILL)
    assert not rest.at_rest(0.40, **STILL)
    assert rest.at_rest(0.415, **STILL)


def test_a_growing_bladder_or_a_moving_centre_is_not_rest():
    rest = RestDetector(hold_s=0.01)
    for k in range(10):  # the bladder grows while the intruder is still: never at rest
        assert not rest.at_rest(0.1 + 0.01 * k, **{**STILL, 'bladder_radius_m': 1e-3 * k})
    rest = RestDetector(hold_s=0.01)
    for k in range(10):
        assert not rest.at_rest(0.1 + 0.01 * k, **{**STILL, 'vx': 3e-3})
    for bad in ({'speed_m_s': 0.0}, {'omega_rad_s': -1.0}, {'hold_s': float('nan')}):
        with pytest.raises(TrialError):
            RestDetector(**bad)


class _SlowingPlant:
    """A plant whose intruder falls, then slows to rest at t = 0.2 s after the release."""

    name = 'slowing'

    def __init__(self) -> None:
        self.advances = 0
        self._state = PlantState(t_s=0.0, released=False, x_m=0.0, y_m=0.0, theta_rad=0.0,
                                 vx_m_s=0.0, vy_m_s=0.0, omega_rad_s=0.0, torque_z_nm=0.0,
                                 bladder_torque_z_nm=0.0, bladder_radius_m=0.0,
                                 pump_duty=0.0)

    def release(self) -> None:
        self._state = replace(self._state, released=True)

    def set_pump(self, duty: float) -> None:
        self._state = replace(self._state, pump_duty=duty)

    def advance(self, dt_s: float) -> PlantState:
        self.advances += 1
        t = self._state.t_s + dt_s
        speed = max(0.0, 0.5 * (0.2 - t))
        self._state = replace(self._state, t_s=t, vy_m_s=-speed, omega_rad_s=10 * speed,
                              y_m=self._state.y_m - speed * dt_s)
        return self._state

    def state(self) -> PlantState:
        return self._state


def test_sim_nodes_plant_wrapper_stops_advancing_once_at_rest():
    plant = _SlowingPlant()
    held = HoldAfter(plant, duration_s=0.8, rest=RestDetector(hold_s=0.05))
    held.release()
    for _ in range(400):  # 0.8 s at 500 Hz
        state = held.advance(0.002)
    # still below 2 mm/s and 0.02 rad/s from t = 0.196 s, held 0.05 s later
    assert held.stopped_at_rest_s == pytest.approx(0.246, abs=0.003)
    assert plant.advances == pytest.approx(0.246 / 0.002, abs=2)
    assert state.t_s == pytest.approx(0.8) and state.vy_m_s == 0.0
    plain = HoldAfter(_SlowingPlant(), duration_s=0.8)
    plain.release()
    for _ in range(400):
        plain.advance(0.002)
    assert plain.stopped_at_rest_s is None and plain.inner.advances == 400
