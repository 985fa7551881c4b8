"""The choice of a rung from the measured error table (sgi_dem.ladder), on a table built
here (every number known) and on the packaged one."""

import json
import math
import subprocess
import sys

import pytest
from sgi_dem.ladder import (
    REFERENCE,
    RUNGS,
    LadderError,
    SceneKind,
    choose,
    load_error_table,
)


def _cond(rot: float, depth: float = 0.1, cpu: float = 1.0, **extra) -> dict:
    return {'beds': 3, 'cpu_s': cpu, 'final_rotation_deg': {'mean': rot, 'se': 1.0, 'n': 3},
            'depth_cm': {'mean': depth, 'se': 0.1, 'n': 3}, **extra}


def _rung(cpu: float, errors: dict[str, float], depth: float = 0.1) -> dict:
    return {'description': 'test', 'summary': {'cpu_s': cpu},
            'conditions': {name: _cond(rot, depth, cpu) for name, rot in errors.items()}}


NAMES = ('b1 off', 'b2 off', 'b2 threshold 40', 'b2 threshold 110')


def _table(**overrides) -> dict:
    rungs = {REFERENCE: _rung(80.0, dict.fromkeys(NAMES, 0.0)),
             'dt_half': _rung(160.0, dict.fromkeys(NAMES, 0.5), depth=0.01),
             'dt_double': _rung(40.0, {'b1 off': 2.0, 'b2 off': -3.0, 'b2 threshold 40': 6.0,
                                       'b2 threshold 110': 1.0}),
             'rom': _rung(0.001, {'b1 off': 1.0, 'b2 off': 9.0, 'b2 threshold 40': 1.0,
                                  'b2 threshold 110': 2.0})}
    rungs.update(overrides)
    return {'rungs': rungs}


def test_the_cheapest_rung_within_every_tolerance_is_chosen_and_says_why():
    table = _table()
    # passive: the ROM misses b2 off by 9 deg, dt_double is within 3 deg
    choice = choose({'final_rotation_deg': 5.0}, SceneKind(2, 'off'), table)
    assert choice.rung == 'dt_double'
    assert choice.worst_errors['final_rotation_deg'] == pytest.approx(3.0)
    assert choice.conditions == ('b2 off',)
    assert 'dt_double' in choice.reasons[0] and '3 deg <= 5' in choice.reasons[0]
    assert any(r.startswith('rom: final_rotation_deg error up to 9') for r in choice.reasons)
    assert choice.scene_changes() == RUNGS['dt_double'][1]
    # threshold trials: the ROM is within 2 deg there, and cheapest
    choice = choose({'final_rotation_deg': 5.0}, SceneKind(2, 'threshold', 70.0), table)
    assert choice.is_rom and choice.cpu_s == pytest.approx(0.001)
    # a tolerance nobody cheaper meets: the reference
    choice = choose({'final_rotation_deg': 1.0}, SceneKind(2, 'off'), table)
    assert choice.rung == REFERENCE and 'no cheaper rung' in choice.reasons[0]


def test_every_metric_named_must_be_met():
    table = _table()
    choice = choose({'final_rotation_deg': 5.0, 'depth_cm': 0.05},
                    SceneKind(2, 'threshold', 70.0), table)
    assert choice.rung == REFERENCE  # every cheaper rung misses depth by 0.1 cm
    assert any('depth_cm error up to 0.1 cm > 0.05' in r for r in choice.reasons)


def test_a_mode_the_plant_does_not_know_is_judged_by_every_condition():
    choice = choose({'final_rotation_deg': 7.0}, SceneKind(2), _table())
    assert choice.rung == 'dt_double'
    assert choice.conditions == ('b2 off', 'b2 threshold 110', 'b2 threshold 40')


def test_scenes_outside_what_was_measured_are_refused_with_the_reason():
    table = _table()
    cases = [(SceneKind(2, 'off', side_wall=True), 'side_wall'),
             (SceneKind(3, 'off'), 'ballast_units'),
             (SceneKind(2, 'threshold', 150.0), 'omega_start_dps'),
             (SceneKind(2, 'on'), 'mode'),
             (SceneKind(1, 'threshold', 70.0), 'mode'),
             (SceneKind(2, 'off', bladder_angle_deg=180.0), 'bladder_angle_deg')]
    for kind, field in cases:
        with pytest.raises(LadderError) as info:
            choose({'final_rotation_deg': 5.0}, kind, table)
        assert info.value.field == field, (kind, info.value)


def test_a_tolerance_below_the_references_own_error_is_said_to_be_relative_to_it():
    choice = choose({'final_rotation_deg': 0.2}, SceneKind(2, 'off'), _table())
    assert choice.rung == REFERENCE
    assert any(r.startswith('note: final_rotation_deg tolerance 0.2 deg is below') and
               'dt_half changes it by up to 0.5' in r for r in choice.reasons)
    choice = choose({'final_rotation_deg': 5.0}, SceneKind(2, 'off'), _table())
    assert not any(r.startswith('note:') for r in choice.reasons)


def test_bad_tolerances_and_a_rom_that_left_its_range_count_as_misses():
    for bad in ({}, {'rotation': 5.0}, {'final_rotation_deg': -1.0},
                {'final_rotation_deg': math.nan}):
        with pytest.raises(LadderError):
            choose(bad, SceneKind(2, 'off'), _table())
    rom = _rung(0.001, dict.fromkeys(NAMES, 0.0))
    rom['conditions']['b2 off']['outside_rom'] = 'the disk reached the floor'
    choice = choose({'final_rotation_deg': 5.0}, SceneKind(2, 'off'), _table(rom=rom))
    assert choice.rung == 'dt_double'
    assert any(r.startswith('rom:') and 'could not run' in r for r in choice.reasons)
    dt_double = _table()['rungs']['dt_double']
    dt_double['conditions']['b2 off']['failed'] = ['OverlapGuardError: overlap ...']
    choice = choose({'final_rotation_deg': 5.0}, SceneKind(2, 'off'),
                    _table(rom=rom, dt_double=dt_double))
    assert choice.rung == REFERENCE  # a rung that tripped a guard there does not qualify


def test_the_packaged_table_is_the_ladders_and_its_choice_holds_against_it():
    table = load_error_table()
    assert REFERENCE in table['rungs'] and 'rom' in table['rungs']
    assert set(table['rungs']) - {'rom'} <= set(RUNGS)
    choice = choose({'final_rotation_deg': 5.0}, SceneKind(2, 'threshold', 70.0))
    chosen = table['rungs'][choice.rung]
    for name in choice.conditions:  # within tolerance on every condition it was judged by
        assert abs(chosen['conditions'][name]['final_rotation_deg']['mean']) <= 5.0, name
    cheaper = [r for r, e in table['rungs'].items()
               if e['summary']['cpu_s'] < choice.cpu_s and r not in ('dt_half',
                                                                    'stiffness_double')]
    for rung in cheaper:  # every cheaper rung was passed over, and the reasons say why
        assert any(line.startswith(f'{rung}:') for line in choice.reasons[1:]), rung


def _cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'sgi_dem.cli', *argv], capture_output=True,
                          text=True, timeout=120)


def test_the_engine_cli_runs_the_rung_auto_chooses_and_refuses_what_was_not_measured():
    proc = _cli('trial', '--model', 'auto', '--ballast', '2', '--mode', 'threshold',
                '--tolerance', 'final_rotation_deg=1000', '--duration', '0.7')
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary['model'] == 'rom'  # the cheapest rung meets any tolerance that loose
    assert summary['model_reasons'][0].startswith('rom: the cheapest rung')
    proc = _cli('trial', '--model', 'auto', '--side-wall', 'left')
    assert proc.returncode == 2 and 'no rung was measured with a side wall' in proc.stderr
    proc = _cli('choose_model', '--ballast', '2', '--mode', 'threshold', '--omega-start-dps',
                '70', '--tolerance', 'final_rotation_deg=5')
    assert proc.returncode == 0, proc.stderr
    answer = json.loads(proc.stdout)
    assert answer['rung'] == choose({'final_rotation_deg': 5.0},
                                    SceneKind(2, 'threshold', 70.0)).rung
    proc = _cli('choose_model', '--ballast', '4', '--mode', 'threshold')
    assert proc.returncode == 2 and 'no condition of this mode was measured' in proc.stderr
