"""The process supervisor with real child processes: lines, exits, the stop sequence."""

from pathlib import Path
import signal
import sys

from fixtures.processes import wait_until
import pytest
from sgi_common.process import OutputTimeout, ProcessError, ProcessExited, Supervised

# Starts child processes (Python interpreters), so not a unit test.
pytestmark = pytest.mark.graph

PY = sys.executable


def start(tmp_path: Path, code: str, **kwargs) -> Supervised:
    return Supervised.start([PY, '-u', '-c', code], name='child',
                            log_path=tmp_path / 'child.log', **kwargs)


def test_waits_for_a_line_and_reads_the_output_without_blocking(tmp_path):
    proc = start(tmp_path, 'import sys\nprint("starting")\nprint("ready 42", flush=True)\n'
                 'import time\ntime.sleep(30)')
    try:
        match = proc.wait_for_output(r'ready (\d+)', timeout_s=20.0)
        assert match.group(1) == '42'
        assert 'starting' in proc.output() and proc.running()
    finally:
        assert proc.stop(grace_s=5.0) is not None
    assert proc.returncode is not None and not proc.running()


def test_an_exit_before_the_line_names_the_code_and_quotes_the_output(tmp_path):
    proc = start(tmp_path, 'print("bad config: x=3")\nraise SystemExit(7)')
    with pytest.raises(ProcessExited, match='exited with 7') as info:
        proc.wait_for_output('ready', timeout_s=20.0)
    assert info.value.returncode == 7 and 'bad config: x=3' in str(info.value)


def test_a_line_that_never_comes_times_out(tmp_path):
    proc = start(tmp_path, 'print("still working", flush=True)\nimport time\ntime.sleep(30)')
    try:
        proc.wait_for_output('still working', timeout_s=20.0)  # started, however loaded
        with pytest.raises(OutputTimeout, match="did not print 'ready' within 0.3 s") as info:
            proc.wait_for_output('ready', timeout_s=0.3)
        assert 'still working' in info.value.tail
    finally:
        proc.stop(grace_s=5.0)


COOPERATIVE_CHILD = ('import time\ntry:\n    print("up", flush=True)\n'
                     '    time.sleep(30)\nexcept KeyboardInterrupt:\n    print("cleaned up")\n'
                     '    raise SystemExit(3)')


def test_sigint_ends_a_cooperative_child_with_its_own_code(tmp_path):
    proc = start(tmp_path, COOPERATIVE_CHILD)
    proc.wait_for_output('up', timeout_s=20.0)
    assert proc.stop(grace_s=10.0) == 3
    assert 'cleaned up' in proc.output()


def test_sigint_reaches_a_child_started_while_this_process_ignores_it(tmp_path):
    """As under nohup, or as a background job of a script: the child must not inherit
    the ignored SIGINT, or stop() waits out its grace and ends it with SIGTERM."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        proc = start(tmp_path, COOPERATIVE_CHILD)
    finally:
        signal.signal(signal.SIGINT, previous)
    proc.wait_for_output('up', timeout_s=20.0)
    assert proc.stop(grace_s=10.0) == 3, proc.output()
    assert 'cleaned up' in proc.output()


def test_a_child_that_ignores_sigint_and_sigterm_is_killed(tmp_path):
    proc = start(tmp_path, 'import signal, time\n'
                 'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                 'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
                 'print("stubborn", flush=True)\ntime.sleep(60)')
    proc.wait_for_output('stubborn', timeout_s=20.0)
    assert proc.stop(grace_s=0.3) == -signal.SIGKILL


def test_environment_is_added_to_this_one(tmp_path):
    proc = start(tmp_path, 'import os\nprint(os.environ["SGI_PROCESS_TEST"], '
                 'os.environ["PATH"] != "")', env={'SGI_PROCESS_TEST': 'forty-two'})
    assert proc.wait(20.0) == 0
    assert proc.output().split() == ['forty-two', 'True']


def test_kill_group_ends_the_grandchildren_of_a_new_session(tmp_path):
    code = ('import subprocess, sys, time\n'
            'g = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])\n'
            'print("grandchild", g.pid, flush=True)\ntime.sleep(60)')
    proc = start(tmp_path, code, new_session=True)
    grandchild = int(proc.wait_for_output(r'grandchild (\d+)', timeout_s=20.0).group(1))
    proc.kill_group()
    assert proc.wait(10.0) == -signal.SIGKILL
    # Re-parented to init, the grandchild got the group's SIGKILL too: gone or a zombie.
    assert wait_until(lambda: _gone(grandchild), 10.0)


def _gone(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ('Z', 'X')


def test_kill_group_needs_a_session_of_its_own(tmp_path):
    proc = start(tmp_path, 'pass')
    proc.wait(20.0)
    with pytest.raises(ProcessError, match='no process group'):
        proc.kill_group()


def test_without_a_log_the_output_is_inherited(tmp_path, capfd):
    proc = Supervised.start([PY, '-c', 'print("to the terminal")'])
    assert proc.wait(20.0) == 0
    assert proc.output() == ''
    assert 'to the terminal' in capfd.readouterr().out
