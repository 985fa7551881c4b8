"""JSON that Python's parser refuses with more than JSONDecodeError (an integer past the
4300-digit limit: ValueError; nesting past the recursion limit: RecursionError) is treated
as unreadable where bags are read offline, not raised out of the report."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from sgi_analysis import bag_io

DEEP = '[' * 100_000 + ']' * 100_000
HUGE = '{"n": ' + '4' * 5000 + '}'


@pytest.mark.parametrize('text', [DEEP, HUGE, '{'])
def test_bag_records_that_cannot_be_parsed_are_skipped(text):
    assert bag_io._json_record(SimpleNamespace(data=text), 5) is None
    assert bag_io._decode_metadata_value(text) == text
    assert bag_io._json_record(SimpleNamespace(data='{"a": 1}'), 5) == {'a': 1,
                                                                       'log_time_ns': 5}
