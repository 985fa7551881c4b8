"""Summary arithmetic and its JSON file."""

import math

import pytest
from sgi_release.errors import SummaryError
from sgi_release.summary import (
    TrialSummary,
    count_gaps,
    integrate_rotation_deg,
    motion_summary,
    read_summary_json,
    write_summary_json,
)


def test_trapezoid_is_exact_for_a_linear_ramp_on_uneven_stamps():
    stamps = [0.0, 0.001, 0.0035, 0.004, 0.01]
    omega = [math.radians(100.0 * t) for t in stamps]  # 100 deg/s^2 ramp
    assert integrate_rotation_deg(stamps, omega) == pytest.approx(0.5 * 100.0 * 0.01 ** 2)


def test_non_increasing_stamps_rejected():
    with pytest.raises(SummaryError, match='index 2'):
        integrate_rotation_deg([0.0, 0.1, 0.1], [0.0, 0.0, 0.0])


def test_motion_summary_starts_at_the_release_and_skips_bad_samples():
    stamps = [0.9, 1.0, 1.1, 1.1, 1.2]
    omega = [5.0, -1.0, float('nan'), -1.0, -1.0]
    rotation, peak, used, gaps = motion_summary(stamps, omega, release_s=1.0)
    assert gaps == 0
    assert used == 3  # 1.0, 1.1 (the finite one of the two) and 1.2
    assert rotation == pytest.approx(math.degrees(-0.2))
    assert peak == pytest.approx(math.degrees(1.0))


def test_summary_json_round_trip_and_foreign_file(tmp_path):
    summary = TrialSummary('t1', {'mode': 'off'}, 'ok', rotation_deg=12.5)
    path = write_summary_json(tmp_path / 'a' / 't1.json', summary)
    assert read_summary_json(path)['rotation_deg'] == 12.5
    assert summary.to_metadata()['rotation_deg'] == '12.5'
    (tmp_path / 'x.json').write_text('{"outcome": "ok"}')
    with pytest.raises(SummaryError):
        read_summary_json(tmp_path / 'x.json')


def test_gaps_are_counted():
    stamps = [i * 0.002 for i in range(100) if i not in (40, 41, 70)]
    assert count_gaps(stamps) == 2
