"""A bad start-up value ends a node with exit 2 and ONE line naming it, never a traceback.

``device_url:=http://`` passed the release node's old check (it only looked at the prefix)
and crashed it in the HTTP client's constructor; the controller and the release node printed
a traceback on a bad start-up parameter where the bridge exited 2 with one line.
"""

from __future__ import annotations

from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('package, executable, name, value, reason', [
    ('sgi_release', 'release_node', 'device_url', 'http://', 'has no host'),
    ('sgi_release', 'release_node', 'device_url', 'ftp://x', 'scheme must be http'),
    ('sgi_release', 'release_node', 'device_url', 'http://127.0.0.1:70000', 'out of range'),
    ('sgi_release', 'release_node', 'request_timeout_s', '0.0', 'request_timeout_s'),
    ('sgi_bridge', 'bridge_node', 'device_url', 'http://', 'has no host'),
    ('sgi_bridge', 'bridge_node', 'device_url', 'http://127.0.0.1:0', 'port 0'),
    ('sgi_control', 'controller_node', 'duty', '0.0', 'duty'),
    ('sgi_control', 'controller_node', 'mode', 'sometimes', 'sometimes'),
])
def test_bad_start_value_exits_2_with_one_line(package, executable, name, value, reason,
                                               launcher):
    proc = launcher.ros_run(package, executable, params={name: value})
    assert wait_until(lambda: proc.popen.poll() is not None, scaled(30.0)), proc.output()
    lines = [line for line in proc.output().splitlines() if line.strip()]
    assert proc.popen.returncode == 2, lines
    assert len(lines) == 1, lines
    assert lines[0].startswith(f'{executable}: refusing to start: '), lines
    assert name in lines[0] and reason in lines[0], lines
