"""A small process supervisor: start a command, watch its output, always end it by its pid.

Used wherever the workspace starts its own executables (the simulated graph trial, the
simulated and lab campaigns, the tests' process fixtures)::

    proc = Supervised.start(['sim_node', '--ros-args', ...], log_path=logs / 'sim.log')
    proc.wait_for_output(r'sim_node ready', timeout_s=600.0)
    ...
    code = proc.stop()          # SIGINT, then SIGTERM, then SIGKILL, each with a deadline

The child's stdout and stderr go to ``log_path`` (or are inherited when it is None); the
parent reads that file, so reading never blocks and never fills a pipe. Waiting sleeps in
``Popen.wait`` (an exit ends the wait at once). Times are wall seconds (monotonic clock).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from sgi_common.errors import SgiError

POLL_S = 0.05          # between looks at the output while waiting for a line
DEFAULT_GRACE_S = 8.0  # after SIGINT and after SIGTERM
KILL_WAIT_S = 5.0      # after SIGKILL (it cannot be caught; this only bounds the reaping)
TAIL_CHARS = 4000      # of the output quoted in an error


# Run before the child's own program: SIGINT back to its default, then exec (same pid).
_RESTORE_SIGINT = ('import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); '
                   'os.execvp(sys.argv[1], sys.argv[1:])')


def _with_sigint_restored(argv: list[str]) -> list[str]:
    """``argv``, behind a trampoline that restores SIGINT's default when this process ignores
    SIGINT (a background job of a non-interactive shell, nohup). An ignored signal stays
    ignored across exec, a Python child then never raises KeyboardInterrupt, and ``stop``'s
    SIGINT would do nothing for the whole grace period."""
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        return argv
    return [sys.executable, '-c', _RESTORE_SIGINT, *argv]


class ProcessError(SgiError):
    """A supervised process did not do what was waited for; the message has its output."""

    def __init__(self, name: str, message: str, tail: str = '') -> None:
        self.name = name
        self.tail = tail
        super().__init__(f'{name} {message}' + (f':\n{tail}' if tail else ''))


class ProcessExited(ProcessError):
    """The process ended while a line was awaited; ``returncode`` is its exit code."""

    def __init__(self, name: str, returncode: int, pattern: str, tail: str = '') -> None:
        self.returncode = returncode
        self.pattern = pattern
        super().__init__(name, f'exited with {returncode} before printing {pattern!r}', tail)


class OutputTimeout(ProcessError):
    """The awaited line did not appear before the deadline."""

    def __init__(self, name: str, pattern: str, timeout_s: float, tail: str = '') -> None:
        self.pattern = pattern
        self.timeout_s = timeout_s
        super().__init__(name, f'did not print {pattern!r} within {timeout_s:g} s', tail)


@dataclass
class Supervised:
    """One started child process; see the module docstring."""

    name: str
    popen: subprocess.Popen
    log_path: Path | None = None
    new_session: bool = False
    _read_at: int = field(default=0, repr=False)
    _text: str = field(default='', repr=False)

    @classmethod
    def start(cls, argv: Sequence[str | os.PathLike], *, name: str | None = None,
              log_path: Path | None = None, env: Mapping[str, str] | None = None,
              cwd: Path | None = None, new_session: bool = False,
              stdin_devnull: bool = True) -> Supervised:
        """Start ``argv`` with this process's environment plus ``env``.

        ``log_path``: the file (created, truncated) that gets stdout and stderr; None lets
        the child write to this process's streams. ``new_session``: the child gets its own
        session and process group (a terminal's Ctrl-C reaches only this process, and
        :meth:`kill_group` ends whatever the child started). ``stdin_devnull``: the child
        reads nothing (False: it shares this process's stdin).
        """
        argv = [str(a) for a in argv]
        if not argv:
            raise ValueError('argv is empty: nothing to start')
        name = name or Path(argv[0]).name
        argv = _with_sigint_restored(argv)
        full_env = None if env is None else {**os.environ, **env}
        stdin = subprocess.DEVNULL if stdin_devnull else None
        if log_path is None:
            popen = subprocess.Popen(argv, stdin=stdin, env=full_env, cwd=cwd,
                                     start_new_session=new_session)
        else:
            log_path = Path(log_path)
            log_path.parent.mkdir(parents=True, exist_ok=True)
            # The child keeps its own copy of the descriptor; ours is closed at once.
            with open(log_path, 'wb') as log:
                popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                         stdin=stdin, env=full_env, cwd=cwd,
                                         start_new_session=new_session)
        return cls(name, popen, log_path, new_session)

    # State ---------------------------------------------------------------------------------
    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        """The exit code (negative: the signal that ended it), None while it runs."""
        return self.popen.poll()

    def running(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        """Everything the process has written so far ('' without a log file)."""
        if self.log_path is None:
            return ''
        try:
            with open(self.log_path, 'rb') as log:
                log.seek(self._read_at)
                chunk = log.read()
        except OSError:
            return self._text
        self._read_at += len(chunk)
        self._text += chunk.decode(errors='replace')
        return self._text

    def tail(self, chars: int = TAIL_CHARS) -> str:
        return self.output()[-chars:]

    # Waiting -------------------------------------------------------------------------------
    def wait_for_output(self, pattern: str | re.Pattern[str], timeout_s: float) -> re.Match:
        """Wait until ``pattern`` (a regex, searched in the whole output) appears.

        Raises :class:`ProcessExited` if the process ends first (after a last look at its
        output) and :class:`OutputTimeout` at the deadline; both quote the output's tail.
        """
        regex = re.compile(pattern) if isinstance(pattern, str) else pattern
        deadline = time.monotonic() + timeout_s
        while True:
            code = self.popen.poll()
            hit = regex.search(self.output())
            if hit:
                return hit
            if code is not None:
                raise ProcessExited(self.name, code, regex.pattern, self.tail())
            left = deadline - time.monotonic()
            if left <= 0:
                raise OutputTimeout(self.name, regex.pattern, timeout_s, self.tail())
            self.wait(min(POLL_S, left))

    def wait(self, timeout_s: float | None = None) -> int | None:
        """Wait for the exit at most ``timeout_s`` (None: for ever); the code or None."""
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    # Ending --------------------------------------------------------------------------------
    def send(self, signum: int) -> None:
        """Send ``signum`` if the process still runs."""
        if self.popen.poll() is None:
            try:
                self.popen.send_signal(signum)
            except ProcessLookupError:
                pass  # it ended between the poll and the signal

    def stop(self, grace_s: float = DEFAULT_GRACE_S,
             kill_wait_s: float = KILL_WAIT_S) -> int | None:
        """SIGINT; after ``grace_s`` SIGTERM; after ``grace_s`` more SIGKILL; the exit code.

        Returns at once when the process has already ended. None only if it survived
        SIGKILL for ``kill_wait_s`` (a process stuck in the kernel).
        """
        for signum, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, grace_s),
                               (signal.SIGKILL, kill_wait_s)):
            if self.popen.poll() is not None:
                break
            self.send(signum)
            self.wait(wait_s)
        return self.popen.poll()

    def kill_group(self) -> None:
        """SIGKILL the child's whole process group (only for ``new_session`` children,
        whose group id is their pid: nothing else is in it)."""
        if not self.new_session:
            raise ProcessError(self.name, 'has no process group of its own (started '
                               'without new_session)')
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass  # the group is already empty
