"""``trial``: run one trial of the lab graph from the command line (console script).

The arguments are :mod:`sgi_release.trial_config`'s; the run itself is the runner node's
``main`` (imported only then, so this module stays importable without ROS).

Exit codes: 0 the trial succeeded, 1 it failed (the failed step is printed), 2 bad
arguments, 130 interrupted (the cleanup still ran: pump off, bag closed).
"""

from __future__ import annotations

import sys


def main(args: list[str] | None = None) -> None:
    from sgi_release import trial_runner_node

    sys.exit(trial_runner_node.main(args))


if __name__ == '__main__':
    main()
