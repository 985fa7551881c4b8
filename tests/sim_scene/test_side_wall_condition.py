"""scene_for(scene, condition): a side wall means a walled region and the bladder away from it.

The rule every way into a side-wall trial shares (engine-level ``sim_trial --side-wall``,
sim_node's ``dem.side_wall``, sim_campaign's side_wall conditions): ``periodic_x`` off, and
``bladder.angle_deg`` mirrored about the vertical (180 - angle, mod 360) when the wall is on
the bladder's side. No ROS, no physics.
"""

import math

import pytest
from sgi_common.condition import ConditionError, TrialCondition
from sgi_common.side_wall import bladder_faces, mirrored_angle_deg
from sgi_dem.scene import default_scene
from sgi_dem.trial import scene_for


def _scene_with_bladder_at(angle_deg: float):
    return default_scene().with_changes(bladder__angle_deg=angle_deg)


def _bladder_x(scene) -> float:
    """Body-frame x of the bladder's attachment point (m): < 0 left half, > 0 right half."""
    return scene.intruder.radius_m * math.cos(math.radians(scene.bladder.angle_deg))


def test_open_bed_scene_is_unchanged():
    scene = default_scene()
    assert scene_for(scene, TrialCondition(ballast_units=0)) is scene


@pytest.mark.parametrize('wall, start_deg, expected_deg', [
    ('left', 225.0, 315.0),    # the default (lower left) faces a left wall: to lower right
    ('right', 225.0, 225.0),   # already away from a right wall
    ('right', 315.0, 225.0),
    ('left', 315.0, 315.0),
    ('left', -135.0, 315.0),   # -135 is 225: same side, result in [0, 360)
    ('left', 170.0, 10.0),     # upper half too
    ('right', 270.0, 270.0),   # on the vertical axis: faces neither wall, kept
    ('left', 90.0, 90.0),
])
def test_bladder_is_mirrored_only_when_it_faces_the_wall(wall, start_deg, expected_deg):
    scene = _scene_with_bladder_at(start_deg)
    walled = scene_for(scene, TrialCondition(ballast_units=0, side_wall=wall))
    assert not walled.periodic_x
    assert walled.bladder.angle_deg == pytest.approx(expected_deg, abs=1e-9)
    # Afterwards the bladder is never on the wall's side (x < 0 for left, x > 0 for right).
    x = _bladder_x(walled)
    assert (x > -1e-12) if wall == 'left' else (x < 1e-12)
    # Only the angle and the walls change: same intruder, same bed inputs otherwise.
    assert walled.intruder == scene.intruder
    assert walled.bed_key_dict() == scene.with_changes(periodic_x=False).bed_key_dict()


def test_mirror_is_an_involution_and_sides_are_exclusive():
    for angle in (0.0, 30.0, 135.0, 225.0, 300.0, 359.0):
        assert mirrored_angle_deg(mirrored_angle_deg(angle)) == pytest.approx(angle % 360.0)
        assert not (bladder_faces(angle, 'left') and bladder_faces(angle, 'right'))


def test_scene_for_on_an_already_walled_scene_still_mirrors():
    scene = _scene_with_bladder_at(225.0).with_changes(periodic_x=False)
    walled = scene_for(scene, TrialCondition(ballast_units=0, side_wall='left'))
    assert walled.bladder.angle_deg == pytest.approx(315.0)


def test_bad_side_wall_is_refused_with_the_value():
    with pytest.raises(ConditionError, match="'middle'"):
        TrialCondition(side_wall='middle').validate()
    with pytest.raises(ConditionError, match='0.1'):
        TrialCondition(side_wall='left', side_wall_gap_m=0.1).validate()
