"""The shipped YAML files equal the declared defaults; the trial CLI's argument handling."""

from dataclasses import asdict
from pathlib import Path

import pytest
from sgi_common.condition import SideWall
from sgi_common.params import defaults
from sgi_release.errors import TrialConfigError
from sgi_release.release_config import PARAMETERS, parameter_problem
from sgi_release.trial import TrialConfig
from sgi_release.trial_config import load_trial_config, parse
import yaml

CONFIG = Path(__file__).resolve().parents[2] / 'ros_ws/src/sgi_release/config'


def test_trial_yaml_equals_the_defaults():
    assert asdict(load_trial_config(CONFIG / 'trial.yaml')) == asdict(TrialConfig())


def test_release_node_yaml_equals_the_declared_defaults():
    values = yaml.safe_load((CONFIG / 'release_node.yaml').read_text())
    params = values['/**']['ros__parameters']
    assert params == defaults(PARAMETERS)


@pytest.mark.parametrize('name, value', [
    ('device_url', 'ftp://x'), ('request_timeout_s', float('nan')),
    ('imu_silence_timeout_s', 0.0), ('require_imu', 'yes'), ('token_file', 3),
    ('device_url', 'http://'), ('device_url', 'http://h:70000'), ('device_url', 'http://u:p@h')])
def test_release_parameters_rejected_with_the_value(name, value):
    problem = parameter_problem(name, value)
    assert problem is not None and name in problem


def test_flags_override_the_config_file(tmp_path):
    path = tmp_path / 't.yaml'
    path.write_text('timeout_s: 9.0\nsettle_time_s: 0.5\n')
    ns, condition, config = parse(['--config', str(path), '--timeout-s', '7', '--mode', 'on',
                                   '--side-wall', '--trial-id', 'x'])
    assert config.timeout_s == 7.0 and config.settle_time_s == 0.5
    # A bare --side-wall is the left wall (the flag was a bool before walls had a side).
    assert condition.mode == 'on' and condition.side_wall is SideWall.LEFT and ns.trial_id == 'x'
    _ns, condition, _config = parse(['--side-wall', 'right'])
    assert condition.side_wall is SideWall.RIGHT
    _ns, condition, _config = parse([])
    assert condition.side_wall is SideWall.NONE


@pytest.mark.parametrize('argv, match', [
    (['--timeout-s', 'nan'], 'timeout_s'), (['--ballast', '5'], 'ballast_units'),
    (['--omega-start-dps', '-1'], 'omega_start_dps')])
def test_bad_values_rejected(argv, match):
    with pytest.raises(TrialConfigError, match=match):
        parse(argv)


def test_unknown_setting_in_the_file(tmp_path):
    path = tmp_path / 't.yaml'
    path.write_text('colour: red\n')
    with pytest.raises(TrialConfigError, match='colour'):
        load_trial_config(path)
