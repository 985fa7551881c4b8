"""Bed preparation's progress lines and the pour protocol's cache key (small scene, real
engine; two short batches: a few seconds)."""

from __future__ import annotations

import numpy as np
import pytest
from sgi_dem.bed import PourProgress, prepare_bed
from sgi_dem.errors import SceneConfigError
from sgi_dem.scene import SceneConfig
from test_bed_and_trial import small_scene

# The default scene's bed key under the previous protocol (every batch settled to
# ke_threshold): a bed cached by it must never be read for the current one.
PREVIOUS_DEFAULT_HASH = '3d54f853d7d36830'


class _StepClock:
    """A wall clock that advances 1 s per reading: the progress interval is exact."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def _scene() -> SceneConfig:
    return small_scene(pour__n_batches=2, pour__batch_settle_max_s=0.3, pour__relax_max_s=0.1)


def test_progress_lines_come_at_the_interval_and_say_where_the_pour_is():
    seen: list[PourProgress] = []
    bed = prepare_bed(_scene(), 4, progress=seen.append, progress_every_s=3.0,
                      clock=_StepClock())
    assert len(seen) >= 3
    walls = [p.wall_s for p in seen]
    assert all(b - a >= 3.0 for a, b in zip(walls, walls[1:], strict=False)), walls
    assert [p.phase_index for p in seen] == sorted(p.phase_index for p in seen)
    assert {p.n_phases for p in seen} == {3} and seen[0].phase == 'batch 1/2'
    sims = [p.sim_s for p in seen]
    assert sims == sorted(sims) and sims[-1] <= bed.prep_sim_s + 1e-12
    assert all(0 <= p.n_settled <= p.n_grains and p.ke_ratio >= 0.0 for p in seen)
    # No ETA before the first batch has settled, one after it.
    assert seen[0].eta_s is None and 'ETA after batch 1' in seen[0].text()
    later = [p for p in seen if p.phase_index >= 2]
    assert later and all(p.eta_s is not None and p.eta_s >= 0.0 for p in later)
    text = later[-1].text()
    assert f'/{later[-1].n_grains} grains settled' in text and 'x threshold' in text
    assert 'ETA ' in text and 'sim ' in text
    # The progress is only looked at: the same bed as a pour without it, bit for bit.
    quiet = prepare_bed(_scene(), 4)
    np.testing.assert_array_equal(quiet.pos, bed.pos)
    np.testing.assert_array_equal(quiet.mass, bed.mass)


def test_the_looser_batch_threshold_ends_each_batch_sooner_and_the_bed_still_relaxes():
    scene = _scene()
    previous = scene.with_changes(pour__batch_ke_threshold=scene.pour.ke_threshold)
    looser = prepare_bed(scene, 4)
    old = prepare_bed(previous, 4)
    assert looser.prep_sim_s < old.prep_sim_s
    # Both are levelled and near the fill height, with a random-disk packing.
    for bed in (looser, old):
        assert np.max(bed.pos[:, 1]) <= scene.region_fill_height_m + 1e-9
        assert 0.70 < bed.phi_2d < 0.90


def test_the_bed_key_changes_with_the_pour_protocol():
    scene = SceneConfig().validate()
    assert scene.scene_hash() != PREVIOUS_DEFAULT_HASH
    previous = scene.with_changes(pour__batch_ke_threshold=scene.pour.ke_threshold)
    assert previous.scene_hash() != scene.scene_hash()
    assert previous.scene_hash() != PREVIOUS_DEFAULT_HASH  # the field itself is in the key
    with pytest.raises(SceneConfigError, match='pour.batch_ke_threshold'):
        scene.with_changes(pour__batch_ke_threshold=0.0)
