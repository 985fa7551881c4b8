"""``report BAG_FOLDER --output DIR``: a folder of trial bags -> tables, figures, summary.

Writes into DIR what :func:`sgi_analysis.campaign_report.build_report` writes: ``trials``,
``conditions`` and ``unusable`` tables (CSV and JSON), ``curves.csv``, the figures
``fig4.png``, ``fig3a.png``, ``fig3b.png``, ``fig3c.png`` and ``summary.md``. Exit code 0 if
at least one trial was usable, 2 if none (or no bags), with the reasons printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from sgi_analysis.campaign_report import build_report
from sgi_analysis.errors import AnalysisConfigError

__all__ = ['build_parser', 'build_report', 'main']


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='report', description=__doc__.split('\n\n')[0])
    p.add_argument('bag_folder', type=Path, help='folder searched (recursively) for bags')
    p.add_argument('--output', type=Path, required=True, help='directory of the report')
    return p


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        report = build_report(ns.bag_folder, ns.output)
    except AnalysisConfigError as err:
        print(f'report: {err}', file=sys.stderr)
        return 2
    print((ns.output / 'summary.md').read_text())
    for u in report.unusable:
        print(f'report: NOT USED {u.bag}: {u.kind}: {u.problem}', file=sys.stderr)
    print(f'report: {len(report.results)} trial(s) used, {len(report.unusable)} bag(s) not '
          f'used; tables, figures and summary.md in {ns.output}')
    return 0 if report.results else 2


if __name__ == '__main__':
    sys.exit(main())
