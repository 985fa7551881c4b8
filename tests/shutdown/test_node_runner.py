"""sgi_common.ros.node_runner.run_node with a real node process: the exit codes and hooks."""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys

from fixtures.processes import ProcessLauncher
import pytest

pytestmark = pytest.mark.ros

NODE = Path(__file__).with_name('_runner_node.py')
EXIT_BOUND_S = 6.0


def _start(launcher: ProcessLauncher, kind: str, *params: str):
    argv = [sys.executable, NODE, kind]
    if params:
        argv += ['--ros-args', *[item for p in params for item in ('-p', p)]]
    return launcher.start(argv, name=f'runner_{kind}')


def _wait(proc) -> int:
    try:
        return proc.popen.wait(timeout=EXIT_BOUND_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f'still running {EXIT_BOUND_S} s after the signal:\n{proc.output()}')


@pytest.mark.parametrize('kind, executor', [('single', 'SingleThreadedExecutor'),
                                            ('multi', 'MultiThreadedExecutor')])
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_one_stop_signal_ends_the_node_with_0_after_its_hook(launcher, kind, executor,
                                                             signum):
    proc = _start(launcher, kind, 'label:=hello')
    proc.wait_for_output('hello ready', timeout=30.0)
    proc.popen.send_signal(signum)
    assert _wait(proc) == 0, proc.output()
    out = proc.output()
    assert f'hello before_shutdown with {executor}' in out, out
    assert 'Traceback' not in out, out


@pytest.mark.parametrize('param, words', [
    ('period_s:=-1.0', ['period_s=-1.0', '0.01 <= x <= 1 s']),
    ('period_s:=.nan', ['period_s=nan', 'finite']),
    ('period_s:=fast', ['period_s=', 'type']),
])
def test_a_bad_parameter_exits_2_with_one_line(launcher, param, words):
    proc = _start(launcher, 'single', param)
    assert proc.popen.wait(timeout=30.0) == 2, proc.output()
    lines = [line for line in proc.output().splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith('runner_node: refusing to start: '), lines
    for word in words:
        assert word in lines[0], (word, lines)


def test_a_node_that_winds_down_ends_by_itself_and_a_second_signal_forces_130(launcher):
    proc = _start(launcher, 'winding')
    proc.wait_for_output('runner ready', timeout=30.0)
    proc.popen.send_signal(signal.SIGINT)
    assert _wait(proc) == 7, proc.output()
    out = proc.output()
    assert 'winding down after signal 2' in out and 'before_shutdown' in out, out

    # Long ticks: the second signal arrives while the node is still winding down.
    slow = _start(launcher, 'winding', 'period_s:=1.0', 'label:=slow')
    slow.wait_for_output('slow ready', timeout=30.0)
    slow.popen.send_signal(signal.SIGINT)
    slow.wait_for_output('slow winding down', timeout=10.0)
    slow.popen.send_signal(signal.SIGINT)
    assert _wait(slow) == 130, slow.output()
    assert 'slow before_shutdown' in slow.output()


def test_a_signal_while_the_node_is_built_is_handled_once_it_exists(launcher):
    proc = _start(launcher, 'slowstart')
    proc.wait_for_output('runner ready', timeout=30.0)
    proc.popen.send_signal(signal.SIGINT)
    assert _wait(proc) == 0, proc.output()
    assert 'runner before_shutdown' in proc.output()
