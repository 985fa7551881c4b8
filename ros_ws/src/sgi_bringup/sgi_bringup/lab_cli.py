"""``sgi_lab``: start the lab (or sim) graph of a launch file, show it, stop it on Ctrl-C.

::

    sgi_lab lab intruder_url:=http://192.168.4.1 release_url:=http://192.168.4.2
    sgi_lab sim plant:=scripted namespace:=/sim_a
    sgi_lab path/to/other.launch.xml name:=value ... --dry-run

``lab`` and ``sim`` are the files ``sgi_bringup`` installs (``share/sgi_bringup/launch/``),
the same ones ``ros2 launch sgi_bringup lab.launch.xml`` reads. Each node's output goes to
its own log file; this command prints one line per node (running / exited code / restarts)
at start, on every change and every ``--status-period-s``. One Ctrl-C (SIGINT) or a SIGTERM
stops every node (SIGINT to each, SIGTERM after ``--grace-s``, SIGKILL after as long again)
and exits 0 when all of them ended cleanly, 1 otherwise; a bad launch file or argument is
one line and exit 2.
"""

from __future__ import annotations

import argparse
import datetime
import os
from pathlib import Path
import signal
import sys
import threading
import time

from sgi_common.errors import SgiError

from sgi_bringup.launch_file import find_package_prefix, parse_cli_args, read_launch_file
from sgi_bringup.supervisor import DEFAULT_GRACE_S, LabSupervisor

SHIPPED = ('lab', 'sim')
CLEAN_CODES = (0, -signal.SIGINT)


def launch_path(which: str) -> Path:
    """A shipped graph's launch file (``lab``, ``sim``) or ``which`` as a path."""
    if which in SHIPPED:
        return find_package_prefix('sgi_bringup') / 'share' / 'sgi_bringup' / 'launch' / \
            f'{which}.launch.xml'
    return Path(which)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='sgi_lab', description=__doc__.split('\n\n')[0].strip('`: '),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('launch', help=f'{" or ".join(SHIPPED)} (the shipped graphs) or a '
                   '.launch.xml file')
    p.add_argument('launch_args', nargs='*', metavar='name:=value',
                   help="launch arguments (the file's <arg> elements)")
    p.add_argument('--log-dir', type=Path, default=None,
                   help='folder of the node logs (default: sgi_lab_logs/<date-time>/)')
    p.add_argument('--grace-s', type=float, default=DEFAULT_GRACE_S,
                   help='s after SIGINT before SIGTERM, and after SIGTERM before SIGKILL '
                   f'(default {DEFAULT_GRACE_S:g})')
    p.add_argument('--status-period-s', type=float, default=10.0,
                   help='s between status tables (default 10; changes print at once)')
    p.add_argument('--dry-run', action='store_true',
                   help="print each node's command line and environment, start nothing")
    return p


def main(argv: list[str] | None = None) -> int:
    ns = parser().parse_args(argv)
    if not ns.grace_s > 0 or not ns.status_period_s > 0:
        print('sgi_lab: --grace-s and --status-period-s must be > 0', file=sys.stderr)
        return 2
    try:
        path = launch_path(ns.launch)
        nodes = read_launch_file(path, parse_cli_args(ns.launch_args))
        if ns.dry_run:
            for node in nodes:
                env = ' '.join(f'{k}={v}' for k, v in sorted(node.env.items()))
                print(f'{node.fqn}: {env} {" ".join(node.argv({**os.environ, **node.env}))}')
            return 0
        log_dir = ns.log_dir or Path('sgi_lab_logs') / datetime.datetime.now().strftime(
            '%Y%m%d-%H%M%S')
        supervisor = LabSupervisor(nodes, log_dir.resolve())
        for run in supervisor.runs:
            run.spec.executable_path({**os.environ, **run.spec.env})
    except (SgiError, OSError) as error:
        print(f'sgi_lab: {error}', file=sys.stderr)
        return 2

    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    domains = sorted({run.spec.env.get('ROS_DOMAIN_ID', os.environ.get('ROS_DOMAIN_ID', '0'))
                      for run in supervisor.runs})
    say(f'{path.name}: {len(nodes)} nodes, ROS_DOMAIN_ID {", ".join(domains)}, logs in '
        f'{supervisor.log_dir}; Ctrl-C stops them all')
    unexpected = False
    try:
        supervisor.start_all()
        table(supervisor)
        next_table = 0.0
        while not stop.is_set():
            events = supervisor.poll()
            for event in events:
                say(event)
                unexpected = True
            now = time.monotonic()
            if events or now >= next_table:
                if next_table:
                    table(supervisor)
                next_table = now + ns.status_period_s
            stop.wait(0.2)
    except SgiError as error:
        say(f'{error}')
        unexpected = True
    finally:
        say(f'stopping {len(supervisor.running())} nodes (SIGINT; SIGTERM after '
            f'{ns.grace_s:g} s, SIGKILL after {2 * ns.grace_s:g} s)')
        codes = supervisor.stop_all(ns.grace_s)
        table(supervisor)
    clean = all(code in CLEAN_CODES for code in codes.values())
    say('all nodes stopped' + ('' if clean else ' (not every one cleanly)'))
    return 0 if clean and not unexpected else 1


def say(line: str) -> None:
    print(f'[sgi_lab] {line}', flush=True)


def table(supervisor: LabSupervisor) -> None:
    for line in supervisor.status_lines():
        print(f'  {line}', flush=True)


if __name__ == '__main__':
    sys.exit(main())
