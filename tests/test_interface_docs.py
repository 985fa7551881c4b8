"""The parameter tables of docs/interfaces.md and docs/interfaces/<node>.md are the specs'.

scripts/gen_interface_docs.py writes them from each node's ParamSpec table; this test runs
its check, so a spec changed without regenerating the docs fails here.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import sys

import pytest

TOP = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def gen():
    spec = importlib.util.spec_from_file_location('gen_interface_docs',
                                                  TOP / 'scripts' / 'gen_interface_docs.py')
    module = importlib.util.module_from_spec(spec)
    sys.modules['gen_interface_docs'] = module
    spec.loader.exec_module(module)
    return module


def test_every_page_and_the_index_match_the_specs(gen):
    problems = gen.generate(check=True)
    assert problems == [], '\n'.join(problems) + '\nrun: python scripts/gen_interface_docs.py'


def test_every_node_with_specs_has_its_page_and_the_index_links_it(gen):
    index = gen.INDEX.read_text()
    for doc in gen.NODES:
        specs = gen.specs_of(doc)
        assert specs, f'{doc.module}.{doc.attribute} is missing'
        page = gen.PAGES / f'{doc.node}.md'
        text = page.read_text()
        assert f'<!-- params:{doc.node} -->' in text
        for spec in specs:
            assert f'| `{spec.name}` |' in text, (doc.node, spec.name)
        assert f'(interfaces/{doc.node}.md)' in index, doc.node


def test_a_changed_spec_is_noticed(gen):
    from sgi_common.params import ParamSpec, markdown_table

    page = (gen.PAGES / 'controller_node.md').read_text()
    doc = next(d for d in gen.NODES if d.node == 'controller_node')
    changed = (*gen.specs_of(doc), ParamSpec('extra_s', 1.0, 'a new parameter', 's'))
    rewritten = gen._replace_block(page, 'controller_node', markdown_table(changed))
    assert rewritten != page and '| `extra_s` |' in rewritten
