"""recorder_node's parameter table on its own: the shipped YAML, the refusals and the topics."""

from __future__ import annotations

from pathlib import Path
import re

import pytest
from sgi_common import topics
from sgi_common.params import ParamValueError, by_name, check, defaults
from sgi_recording.recorder_config import DEFAULT_TOPICS, PARAMETERS
import yaml

CONFIG = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'sgi_recording' / 'config' \
    / 'recorder_node.yaml'
SPECS = by_name(PARAMETERS)


def test_the_shipped_yaml_holds_exactly_the_defaults():
    shipped = yaml.safe_load(CONFIG.read_text())['/**']['ros__parameters']
    assert shipped == defaults(PARAMETERS)


def test_every_default_topic_is_a_topic_of_the_graph():
    assert [topics.by_name(name).name for name in DEFAULT_TOPICS] == DEFAULT_TOPICS
    assert len(set(DEFAULT_TOPICS)) == len(DEFAULT_TOPICS)


@pytest.mark.parametrize('name, value, reason', [
    ('flush_period_s', float('nan'), 'must be a finite number'),
    ('flush_period_s', 0.0, 'must be 0.01 <= x <= 10 s'),
    ('chunk_size_bytes', 100, 'must be 4096 <= x <= 67108864 bytes'),
    ('queue_size', 10, 'must be 100 <= x <= 10000000 messages'),
    ('bag_prefix', '../escape', 'must be a plain name (no / or leading .)'),
    ('bag_prefix', '.hidden', 'must be a plain name'),
    ('bag_prefix', ' ', 'must be a non-empty string'),
    ('output_dir', '', 'must be a non-empty string'),
    ('topics', 'imu/data_raw', 'must be a list of str'),
])
def test_bad_values_are_refused_naming_the_parameter_and_the_value(name, value, reason):
    with pytest.raises(ParamValueError, match=re.escape(reason)) as err:
        check(SPECS[name], value)
    assert str(err.value).startswith(f'{name}={value!r}: ')


def test_good_values_are_accepted_as_given():
    assert check(SPECS['flush_period_s'], 1) == 1.0  # YAML's 1 for 1.0
    assert check(SPECS['bag_prefix'], 'trial_b2') == 'trial_b2'
    assert check(SPECS['output_dir'], '/data/bags') == '/data/bags'
    read_only = {spec.name for spec in PARAMETERS if spec.read_only}
    assert read_only == {'topics', 'record_all', 'exclude_topics', 'queue_size',
                         'subscription_depth', 'discovery_period_s', 'status_period_s'}
