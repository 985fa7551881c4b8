"""Start the nodes of a launch file, watch them, restart the respawning ones, stop them all.

The ROS-free core of ``sgi_lab`` over :class:`sgi_common.process.Supervised`. Every child
gets its own session (a terminal's Ctrl-C reaches only the supervisor, which then stops the
children itself, once each) and its own log file. Stopping is by pid: SIGINT to every
node at once, SIGTERM to those still running after ``grace_s``, SIGKILL after ``grace_s``
more. Times are wall seconds on the monotonic clock.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
import signal
import time

from sgi_common.process import KILL_WAIT_S, Supervised

from sgi_bringup.launch_file import NodeLaunch

__all__ = ['DEFAULT_GRACE_S', 'LabSupervisor', 'NodeRun']

DEFAULT_GRACE_S = 8.0
POLL_S = 0.05


@dataclass
class NodeRun:
    """One node of the graph and its current process."""

    spec: NodeLaunch
    log_path: Path
    proc: Supervised | None = None
    restarts: int = 0
    last_code: int | None = None
    restart_at: float | None = None  # monotonic s of a pending respawn
    reported: bool = False  # the current process's exit has been reported

    def state(self) -> str:
        """``running``, ``exited <code>`` or ``restarting`` (a respawn is pending)."""
        if self.proc is not None and self.proc.running():
            return 'running'
        if self.restart_at is not None:
            return 'restarting'
        return f'exited {self.last_code}' if self.last_code is not None else 'not started'

    def line(self) -> str:
        pid = f'pid {self.proc.pid}' if self.proc is not None and self.proc.running() else '-'
        return (f'{self.spec.fqn:<28} {self.state():<14} {pid:<11} restarts {self.restarts}'
                f'  log {self.log_path}')


class LabSupervisor:
    """The processes of ``nodes`` (see the module docstring)."""

    def __init__(self, nodes: Sequence[NodeLaunch], log_dir: Path,
                 env: Mapping[str, str] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.env = dict(os.environ if env is None else env)
        self.runs = [NodeRun(spec, self.log_dir / f'{n:02d}_{_file_name(spec.fqn)}.log')
                     for n, spec in enumerate(nodes)]
        self.stopping = False

    def _start(self, run: NodeRun) -> None:
        env = {**self.env, **run.spec.env, 'PYTHONUNBUFFERED': '1',
               'RCUTILS_LOGGING_BUFFERED_STREAM': '0'}
        if run.proc is not None:  # a respawn: keep the earlier output beside the new one
            run.log_path.replace(run.log_path.with_suffix(f'.{run.restarts}.log'))
        run.proc = Supervised.start(run.spec.argv(env), name=run.spec.fqn,
                                    log_path=run.log_path, env=env, new_session=True)
        run.restart_at = None
        run.reported = False

    def start_all(self) -> None:
        """Start every node in file order (an uninstalled executable raises first)."""
        for run in self.runs:
            run.spec.executable_path({**self.env, **run.spec.env})
        for run in self.runs:
            self._start(run)

    def poll(self, now: float | None = None) -> list[str]:
        """Look at every node once; respawn those due; one line per change since last time."""
        now = time.monotonic() if now is None else now
        events = []
        for run in self.runs:
            if run.proc is None:
                continue
            if run.restart_at is not None:
                if now >= run.restart_at and not self.stopping:
                    run.restarts += 1
                    self._start(run)
                    events.append(f'{run.spec.fqn} restarted (restart {run.restarts}), '
                                  f'pid {run.proc.pid}')
                continue
            code = run.proc.returncode
            if code is None or run.reported:
                continue
            run.last_code = code
            run.reported = True
            tail = run.proc.tail(600).strip().splitlines()[-3:]
            why = f'; last lines: {" | ".join(tail)}' if tail else ''
            if run.spec.respawn and not self.stopping:
                run.restart_at = now + run.spec.respawn_delay_s
                events.append(f'{run.spec.fqn} exited with {code}, restart in '
                              f'{run.spec.respawn_delay_s:g} s{why}')
            else:
                events.append(f'{run.spec.fqn} exited with {code}{why}')
        return events

    def running(self) -> list[NodeRun]:
        return [run for run in self.runs if run.proc is not None and run.proc.running()]

    def status_lines(self) -> list[str]:
        return [run.line() for run in self.runs]

    def stop_all(self, grace_s: float = DEFAULT_GRACE_S) -> dict[str, int | None]:
        """SIGINT to every node, SIGTERM after ``grace_s``, SIGKILL after as long again.

        Returns ``{fqn: exit code}`` (None: it survived SIGKILL, a process stuck in the
        kernel). No respawn happens once this is called.
        """
        self.stopping = True
        for run in self.runs:
            run.restart_at = None
        for signum, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, grace_s),
                               (signal.SIGKILL, KILL_WAIT_S)):
            alive = self.running()
            if not alive:
                break
            for run in reversed(alive):
                run.proc.send(signum)
            deadline = time.monotonic() + wait_s
            while self.running() and time.monotonic() < deadline:
                self.running()[0].proc.wait(POLL_S)
        self.poll()
        return {run.spec.fqn: (run.proc.returncode if run.proc is not None else None)
                for run in self.runs}


def _file_name(fqn: str) -> str:
    return fqn.strip('/').replace('/', '_')
