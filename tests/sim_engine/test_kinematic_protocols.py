"""The fitting protocols of sgi_dem.kinematic: their segments, a short real run on the cached
bed of seed 0, and the JSON round trip.

Tolerances: prescribed positions to 1e-9 m (interval means of exact point values); the
6-digit JSON rounding to 1e-5 relative.
"""

import json
import math

import numpy as np
import pytest
from sgi_dem.bed import bed_cache_path
from sgi_dem.errors import TrialError
from sgi_dem.kinematic import (
    PROTOCOLS,
    SERIES_NAMES,
    KinematicRun,
    Protocol,
    Segment,
    get_protocol,
    run_protocol,
)
from sgi_dem.scene import default_scene

DOWN_S = 0.006        # s, the short run: down at 0.3 m/s ...
ACROSS_S = 0.004      # s, ... then right at 0.1 m/s while turning at 2 rad/s
SHORT = Protocol('short', (Segment(DOWN_S, vy_m_s=-0.3),
                           Segment(ACROSS_S, vx_m_s=0.1, omega_rad_s=2.0)))


def test_the_named_protocols_stop_where_they_should():
    assert set(PROTOCOLS) == {'push_down_0.1', 'push_down_0.3', 'push_turn_0.3', 'drag_right',
                              'rotate_ccw', 'inflate_held'}
    for speed in (0.1, 0.3):
        p = get_protocol(f'push_down_{speed}')
        (seg,) = p.segments
        assert (seg.vx_m_s, seg.vy_m_s, seg.omega_rad_s, seg.pump_duty) == (0, -speed, 0, 0)
        assert p.displacement() == pytest.approx((0.0, 0.15, 0.0), abs=1e-15)
        assert p.duration_s == pytest.approx(0.15 / speed)
    for name in ('drag_right', 'rotate_ccw', 'inflate_held'):
        first = PROTOCOLS[name].segments[0]
        assert first.vy_m_s == -0.3 and first.duration_s * 0.3 == pytest.approx(0.06)
    (turn,) = PROTOCOLS['push_turn_0.3'].segments
    assert (turn.vx_m_s, turn.vy_m_s, turn.omega_rad_s) == (0.0, -0.3, 3.0)
    assert PROTOCOLS['push_turn_0.3'].displacement() == pytest.approx((0.0, 0.15, 1.5))
    drag = PROTOCOLS['drag_right']
    assert drag.displacement() == pytest.approx((0.015, 0.06, 0.0))
    assert drag.segments[1] == Segment(0.15, vx_m_s=0.1)
    rotate = PROTOCOLS['rotate_ccw']
    assert rotate.displacement() == pytest.approx((0.0, 0.06, 0.45))
    assert rotate.segments[1] == Segment(0.15, omega_rad_s=3.0)
    inflate = PROTOCOLS['inflate_held']
    assert inflate.segments[1:] == (Segment(0.02), Segment(0.12, pump_duty=1.0))
    assert inflate.displacement() == pytest.approx((0.0, 0.06, 0.0))
    assert default_scene().bladder.angle_deg == 225.0      # lower left, as the protocol says


def test_segments_and_protocols_refuse_bad_values():
    for bad in ({'duration_s': 0.0}, {'duration_s': 0.1, 'pump_duty': 1.5},
                {'duration_s': 0.1, 'vx_m_s': math.nan}):
        with pytest.raises(TrialError):
            Segment(**bad)
    with pytest.raises(TrialError):
        Protocol('empty', ())
    with pytest.raises(TrialError):
        get_protocol('push_sideways')


@pytest.fixture(scope='module')
def short_run():
    if not bed_cache_path(default_scene(), 0).exists():
        pytest.skip('the default bed of seed 0 is not in the cache (prepare_bed --seeds 0)')
    return run_protocol(SHORT, 0, sample_every_s=1e-3)


@pytest.mark.slow
def test_a_short_run_samples_the_prescribed_motion_and_the_resistance(short_run):
    run = short_run
    n = len(run.t_s)
    assert n == 10                                    # 6 + 4 whole 1 ms intervals
    for name in SERIES_NAMES:
        values = getattr(run, name)
        assert values.shape == (n,) and np.all(np.isfinite(values)), name
    assert run.dt_s == pytest.approx(2.1e-6, rel=0.1)
    assert np.all(np.diff(run.t_s) > 0) and 0 < run.t_s[0] < 1e-3 < run.t_s[-1] < 0.01
    down = run.t_s < DOWN_S
    assert down.sum() == 6
    assert np.all(run.vy_m_s[down] == -0.3) and np.all(run.vx_m_s[down] == 0.0)
    assert np.all(run.vx_m_s[~down] == 0.1) and np.all(run.omega_rad_s[~down] == 2.0)
    # the means of exact point values: depth = 0.3 t while descending, then constant; a
    # segment lasts whole engine steps
    t_down = round(DOWN_S / run.dt_s) * run.dt_s
    assert run.depth_m[down] == pytest.approx(0.3 * run.t_s[down], abs=1e-9)
    assert run.depth_m[~down] == pytest.approx(0.3 * t_down, abs=1e-9)
    assert run.x_m[~down] == pytest.approx(0.1 * (run.t_s[~down] - t_down), abs=1e-9)
    assert run.theta_rad[~down] == pytest.approx(2.0 * (run.t_s[~down] - t_down), abs=1e-9)
    assert np.all(run.x_m[down] == 0.0) and np.all(run.theta_rad[down] == 0.0)
    # pushed down into the bed: the bed pushes up (N), the weight excluded
    assert np.all(run.fy_n[down] > 0.0), run.fy_n
    assert np.all(np.abs(run.fy_n) < 50.0) and np.all(np.abs(run.torque_centre_nm) < 1.0)
    assert np.all(run.bladder_radius_m == 0.0) and np.all(run.bladder_fy_n == 0.0)
    # released touching the free surface, which the bed's surface height roughly gives
    assert run.release_y_m - 0.05 == pytest.approx(run.surface_y_m, abs=4e-3)
    assert run.intruder['mass_kg'] == pytest.approx(0.2204 + 2 * 0.02164)
    assert run.ballast_units == 2 and run.scene_hash == default_scene().scene_hash()
    assert run.cpu_s > 0.0


@pytest.mark.slow
def test_a_run_goes_to_json_and_back(short_run):
    run = short_run
    exact = KinematicRun.from_dict(json.loads(json.dumps(run.to_dict())))
    rounded = KinematicRun.from_dict(json.loads(json.dumps(run.to_dict(6))))
    for name in SERIES_NAMES:
        assert np.array_equal(getattr(exact, name), getattr(run, name)), name
        assert getattr(rounded, name) == pytest.approx(getattr(run, name), rel=1e-5,
                                                       abs=1e-300), name
    assert exact.protocol == run.protocol
    for key in ('seed', 'scene_hash', 'ballast_units', 'dt_s', 'surface_y_m', 'release_x_m',
                'release_y_m', 'sample_every_s', 'cpu_s', 'intruder'):
        assert getattr(exact, key) == getattr(run, key), key
