"""The one trial condition: validation naming field and value, names, JSON, the wall rule."""

import json

import numpy as np
import pytest
from sgi_common.condition import (
    BALLAST_UNITS_MAX,
    ConditionError,
    Mode,
    Placement,
    SideWall,
    TrialCondition,
)
from sgi_common.side_wall import bladder_angle_deg, bladder_faces, mirrored_angle_deg


def test_strings_become_the_enums_and_compare_as_their_names():
    c = TrialCondition(ballast_units=np.int64(3), mode='on', placement='onboard',
                       side_wall='right', omega_start_dps=60)
    assert c.mode is Mode.ON and c.placement is Placement.ONBOARD
    assert c.side_wall is SideWall.RIGHT and c.mode == 'on'
    assert type(c.ballast_units) is int and type(c.omega_start_dps) is float


@pytest.mark.parametrize('field, value', [
    ('ballast_units', -1), ('ballast_units', BALLAST_UNITS_MAX + 1), ('ballast_units', 2.0),
    ('ballast_units', True), ('mode', 'sometimes'), ('mode', True), ('placement', 'cloud'),
    ('omega_start_dps', 0.0), ('omega_start_dps', 2000.0), ('omega_start_dps', float('inf')),
    ('side_wall', 'middle'), ('side_wall', 1), ('side_wall_gap_m', 0.1),
    ('side_wall_gap_m', -0.001), ('duty', 0.0), ('duty', 1.5)])
def test_a_bad_field_is_refused_naming_field_and_value(field, value):
    with pytest.raises(ConditionError, match=f'{field} = {value!r}'[:20]) as info:
        TrialCondition(**{field: value})
    assert info.value.field == field


def test_the_simulation_range_goes_beyond_the_rig():
    assert TrialCondition(ballast_units=BALLAST_UNITS_MAX).ballast_units == 10


def test_frozen():
    with pytest.raises(AttributeError):
        TrialCondition().mode = Mode.OFF  # type: ignore[misc]


def test_labels():
    assert TrialCondition().label() == 'b2-threshold-70-offboard'
    assert TrialCondition(mode='off', side_wall='left').label() == 'b2-off-wall'
    assert TrialCondition(mode='on', side_wall='right').label() == 'b2-on-offboard-wall-right'


def test_json_round_trip_and_earlier_forms():
    c = TrialCondition(ballast_units=1, mode='threshold', omega_start_dps=65.0,
                       side_wall='right', side_wall_gap_m=0.02, duty=0.5)
    text = c.to_json()
    assert json.loads(text)['side_wall'] == 'right'
    assert TrialCondition.from_json(text) == c
    # A summary written before walls had a side: a bool, no gap or duty.
    old = {'ballast_units': 0, 'mode': 'off', 'omega_start_dps': 70.0,
           'placement': 'offboard', 'side_wall': True}
    assert TrialCondition.from_dict(old).side_wall is SideWall.LEFT
    assert TrialCondition.from_dict({**old, 'side_wall': False}).side_wall is SideWall.NONE
    with pytest.raises(ConditionError, match='colour'):
        TrialCondition.from_dict({'colour': 'red'})
    with pytest.raises(ConditionError, match='not JSON'):
        TrialCondition.from_json('{')
    for hostile in ('[' * 100_000 + ']' * 100_000, '{"ballast_units": ' + '1' * 5000 + '}'):
        with pytest.raises(ConditionError, match='not JSON'):  # not RecursionError/ValueError
            TrialCondition.from_json(hostile)


def test_with_changes_validates():
    assert TrialCondition().with_changes(mode='off').mode is Mode.OFF
    with pytest.raises(ConditionError, match='duty'):
        TrialCondition().with_changes(duty=2.0)
    with pytest.raises(ConditionError, match='is not a trial condition field'):
        TrialCondition().with_changes(ballast=1)


@pytest.mark.parametrize('wall, start, expected', [
    ('left', 225.0, 315.0), ('right', 225.0, 225.0), ('right', 315.0, 225.0),
    ('left', 170.0, 10.0), ('left', 90.0, 90.0), ('none', 225.0, 225.0)])
def test_the_bladder_goes_to_the_side_away_from_the_wall(wall, start, expected):
    assert bladder_angle_deg(start, wall) == pytest.approx(expected)
    assert not bladder_faces(bladder_angle_deg(start, wall), wall)


def test_mirror_is_an_involution():
    for angle in (0.0, 30.0, 135.0, 225.0, 359.0):
        assert mirrored_angle_deg(mirrored_angle_deg(angle)) == pytest.approx(angle)
