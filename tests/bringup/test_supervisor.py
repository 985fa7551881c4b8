"""sgi_lab's supervisor with real processes of a made-up installed package: a node that
exits is restarted when it respawns, and one that ignores SIGINT and SIGTERM is killed."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import sys

from fixtures.processes import wait_until
import pytest
from sgi_bringup.launch_file import read_launch_file
from sgi_bringup.supervisor import LabSupervisor

pytestmark = pytest.mark.graph

STUBBORN = f"""#!{sys.executable}
import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
print('up', flush=True)
time.sleep(600)
"""
CRASHER = f"""#!{sys.executable}
print('started', flush=True)
raise SystemExit(3)
"""


def fake_prefix(root: Path) -> Path:
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'fakepkg').touch()
    lib = root / 'lib' / 'fakepkg'
    lib.mkdir(parents=True)
    for name, text in (('stubborn', STUBBORN), ('crasher', CRASHER)):
        (lib / name).write_text(text)
        (lib / name).chmod(0o755)
    return root


def test_respawn_and_the_kill_after_the_grace(tmp_path):
    env = {**os.environ, 'AMENT_PREFIX_PATH': str(fake_prefix(tmp_path / 'prefix'))}
    launch = tmp_path / 'fake.launch.xml'
    launch.write_text("""<launch>
      <node pkg="fakepkg" exec="stubborn" name="stubborn" namespace="/rig"/>
      <node pkg="fakepkg" exec="crasher" name="crasher" respawn="true" respawn_delay="0.1"/>
    </launch>""")
    supervisor = LabSupervisor(read_launch_file(launch, env=env), tmp_path / 'logs', env=env)
    supervisor.start_all()
    stubborn, crasher = supervisor.runs
    events: list[str] = []

    def restarted_twice() -> bool:
        events.extend(supervisor.poll())
        return crasher.restarts >= 2

    assert wait_until(restarted_twice, 30), (events, supervisor.status_lines())
    assert any('/crasher exited with 3, restart in 0.1 s' in e for e in events), events
    assert stubborn.state() == 'running'
    assert wait_until(lambda: 'up' in stubborn.proc.output(), 30)
    pid = stubborn.proc.pid
    codes = supervisor.stop_all(grace_s=0.5)
    assert codes['/rig/stubborn'] == -signal.SIGKILL
    assert codes['/crasher'] in (3, -signal.SIGINT)  # exited, or stopped while respawned
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert 'exited -9' in supervisor.status_lines()[0]
    assert crasher.restarts >= 2 and 'restarts' in supervisor.status_lines()[1]
