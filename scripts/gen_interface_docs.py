#!/usr/bin/env python3
"""Regenerate the parameter tables of the interface docs from the nodes' ParamSpec tables.

Each node with a :class:`sgi_common.params.ParamSpec` table has a page
``docs/interfaces/<node>.md``; its table sits between ``<!-- params:<node> -->`` and
``<!-- /params:<node> -->`` and is rewritten from the specs. The same block in
``docs/interfaces.md`` (the index), where present, is rewritten too. A missing page is
created from a short template (edit its prose freely: only the block is regenerated).

Usage (after ``source scripts/env.sh``, so the packages import)::

    python scripts/gen_interface_docs.py          # rewrite the tables
    python scripts/gen_interface_docs.py --check  # exit 1 and list what differs

``tests/test_interface_docs.py`` runs the check.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import importlib
from pathlib import Path
import re
import sys

TOP = Path(__file__).resolve().parents[1]
DOCS = TOP / 'docs'
INDEX = DOCS / 'interfaces.md'
PAGES = DOCS / 'interfaces'


@dataclass(frozen=True)
class NodeDoc:
    """Where a node's parameter specs live and which index section describes the node."""

    node: str
    module: str
    attribute: str
    package: str
    summary: str


NODES: tuple[NodeDoc, ...] = (
    NodeDoc('bridge_node', 'sgi_bridge.bridge_config', 'PARAMETERS', 'sgi_bridge',
            'the intruder board (HTTP) bridged to ROS'),
    NodeDoc('controller_node', 'sgi_common.control.config', 'PARAMETERS', 'sgi_control',
            'the threshold controller'),
    NodeDoc('release_node', 'sgi_release.release_config', 'PARAMETERS', 'sgi_release',
            'the electromagnet of the release board, behind the interlocks'),
    NodeDoc('recorder_node', 'sgi_recording.recorder_config', 'PARAMETERS', 'sgi_recording',
            'rosbag2-compatible MCAP bags of the graph'),
    NodeDoc('sim_node', 'sgi_sim.sim_params', 'PARAMETERS', 'sgi_sim',
            'the simulated intruder and release board'),
    NodeDoc('live_view_node', 'sgi_bringup.live_view', 'PARAMETERS', 'sgi_bringup',
            'the optional Foxglove live view'),
)


def _begin(node: str) -> str:
    return f'<!-- params:{node} -->'


def _end(node: str) -> str:
    return f'<!-- /params:{node} -->'


def _block(node: str, table: str) -> str:
    return f'{_begin(node)}\n{table}{_end(node)}'


def specs_of(doc: NodeDoc) -> tuple | None:
    """The node's ParamSpec table, or None if its module has none (yet)."""
    try:
        module = importlib.import_module(doc.module)
    except ModuleNotFoundError:
        return None
    specs = getattr(module, doc.attribute, None)
    return tuple(specs) if specs is not None else None


def table_of(doc: NodeDoc) -> str | None:
    from sgi_common.params import markdown_table

    specs = specs_of(doc)
    return None if specs is None else markdown_table(specs)


def _template(doc: NodeDoc, table: str) -> str:
    return (
        f'# `{doc.node}` parameters\n\n'
        f'`{doc.node}` ({doc.package}): {doc.summary}. Its topics, services, frames and '
        f'behaviour are in the [interface index](../interfaces.md); this page is its '
        f'parameter table, generated from `{doc.module}.{doc.attribute}` by '
        f'`scripts/gen_interface_docs.py` (do not edit the table by hand).\n\n'
        f'`config/{doc.node}.yaml` of `{doc.package}` holds exactly these defaults. A bad '
        f'value is refused with the reason that names it, never clamped: at start-up the '
        f'node exits with code 2 and one line, later through the parameter service. '
        f'Read-only parameters can only be given at start-up. Ranges are inclusive unless '
        f'written with `<`.\n\n'
        f'{_block(doc.node, table)}\n')


def _replace_block(text: str, node: str, table: str) -> str | None:
    """``text`` with the node's block rewritten, or None if it has no such block."""
    pattern = re.compile(re.escape(_begin(node)) + r'\n.*?' + re.escape(_end(node)), re.S)
    if not pattern.search(text):
        return None
    return pattern.sub(lambda _m: _block(node, table), text, count=1)


def generate(check: bool = False) -> list[str]:
    """Rewrite (or, with ``check``, only compare) every page and the index.

    Returns the problems: files that differ from the specs (check), pages without a block,
    nodes whose specs are missing.
    """
    problems: list[str] = []
    index = INDEX.read_text()
    new_index = index
    for doc in NODES:
        table = table_of(doc)
        if table is None:
            problems.append(f'{doc.node}: no {doc.module}.{doc.attribute} (page not generated)')
            continue
        page = PAGES / f'{doc.node}.md'
        if page.is_file():
            old = page.read_text()
            new = _replace_block(old, doc.node, table)
            if new is None:
                problems.append(f'{page.relative_to(TOP)}: no {_begin(doc.node)} block')
                continue
        else:
            old, new = None, _template(doc, table)
        if new != old:
            if check:
                problems.append(f'{page.relative_to(TOP)}: table differs from '
                                f'{doc.module}.{doc.attribute}')
            else:
                PAGES.mkdir(parents=True, exist_ok=True)
                page.write_text(new)
        replaced = _replace_block(new_index, doc.node, table)
        if replaced is not None:
            new_index = replaced
    if new_index != index:
        if check:
            problems.append(f'{INDEX.relative_to(TOP)}: a parameter table differs from the '
                            'specs')
        else:
            INDEX.write_text(new_index)
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help='only compare; exit 1 if a table differs from the specs')
    args = parser.parse_args(argv)
    problems = generate(check=args.check)
    for problem in problems:
        print(problem, file=sys.stderr)
    differs = [p for p in problems if 'differs' in p or 'no <!--' in p]
    return 1 if differs else 0


if __name__ == '__main__':
    sys.exit(main())
