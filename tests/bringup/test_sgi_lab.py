"""sgi_lab with real processes: the sim graph comes up from the shipped launch file and one
SIGINT stops every node; two lab rigs under two namespaces in one domain stay apart."""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import signal
import urllib.request

from fixtures.processes import executable, wait_until
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

READY = {'sim_node': 'sim_node ready', 'controller_node': 'controller ready',
         'recorder_node': 'recorder ready', 'bridge_node': 'bridge', 'release_node':
         'release node ready'}


def node_logs(log_dir: Path) -> dict[str, str]:
    return {path.stem.split('_', 1)[1]: path.read_text(errors='replace')
            for path in sorted(log_dir.glob('*.log'))}


def pids(output: str) -> set[int]:
    return {int(pid) for pid in re.findall(r' running +pid (\d+) ', output)}


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def start_lab(launcher, tmp_path: Path, name: str, *args: str):
    log_dir = tmp_path / name
    # The default grace (8 s) between SIGINT and SIGTERM, as in the lab.
    proc = launcher.start([executable('sgi_bringup', 'sgi_lab'), *args, '--log-dir',
                           str(log_dir)], name=name)
    return proc, log_dir


def test_sim_graph_comes_up_and_one_sigint_stops_every_node(launcher, tmp_path):
    proc, log_dir = start_lab(launcher, tmp_path, 'sgi_lab', 'sim', 'plant:=scripted',
                              f'output_dir:={tmp_path / "bags"}', 'namespace:=/sim_a')
    proc.wait_for_output(r'(?s)/sim_a/recorder_node +running', timeout=30)
    wanted = {'sim_a_sim_node': 'sim_node ready', 'sim_a_controller_node': 'controller ready',
              'sim_a_recorder_node': 'recorder ready'}
    assert wait_until(lambda: all(text in node_logs(log_dir).get(name, '')
                                  for name, text in wanted.items()), 120), node_logs(log_dir)
    children = pids(proc.output())
    assert len(children) == 3 and all(alive(pid) for pid in children)

    proc.popen.send_signal(signal.SIGINT)
    assert proc.supervised.wait(60) == 0, proc.output()
    assert not [pid for pid in children if alive(pid)]
    assert 'all nodes stopped' in proc.output()
    assert proc.output().count('exited 0') == 3, proc.output()


def info(url: str) -> dict:
    with urllib.request.urlopen(f'{url}/api/v1/info', timeout=5) as reply:
        return json.loads(reply.read())


def test_two_rigs_under_two_namespaces_in_one_domain_stay_apart(launcher, ros_node, tmp_path):
    from sensor_msgs.msg import TimeReference
    from sgi_common.ros.qos import QosKind, profile
    from std_srvs.srv import Trigger
    import yaml

    # Offboard, mode on: arming turns the pump on at once (for max_inflation_s = 2 s).
    shipped = Path(executable('sgi_control', 'controller_node')).parents[2] / 'share' / \
        'sgi_control' / 'config' / 'controller_node.yaml'
    params = yaml.safe_load(shipped.read_text())
    params['/**']['ros__parameters'].update(mode='on', placement='offboard',
                                            imu_silence_timeout_s=1.0)
    controller_params = tmp_path / 'controller_on.yaml'
    controller_params.write_text(yaml.safe_dump(params))

    rigs = {}
    for n, rig in enumerate(('rig_a', 'rig_b')):
        release = launcher.ros_run('sgi_bridge', 'release_emulator', '--seed', str(3 + n))
        release_url = release.wait_for_output(r'LISTENING (http://\S+)', 60).group(1)
        intruder = launcher.ros_run('sgi_bridge', 'intruder_emulator', '--motion', 'scripted',
                                    '--rate-hz', '200', '--release-board', release_url,
                                    '--seed', str(21 + n))
        intruder_url = intruder.wait_for_output(r'LISTENING (http://\S+)', 60).group(1)
        proc, log_dir = start_lab(
            launcher, tmp_path, f'sgi_lab_{rig}', 'lab', f'namespace:=/{rig}',
            f'domain:={os.environ["ROS_DOMAIN_ID"]}', f'intruder_url:={intruder_url}',
            f'release_url:={release_url}', 'recorder:=false',
            f'controller_params:={controller_params}')
        rigs[rig] = {'url': intruder_url, 'proc': proc, 'boot_id': info(intruder_url)['boot_id'],
                     'sources': set()}

    def on_reference(rig):
        return lambda msg: rigs[rig]['sources'].add(msg.source.split(':')[0])

    for rig in rigs:
        ros_node.node.create_subscription(TimeReference, f'/{rig}/imu/time_reference',
                                          on_reference(rig), profile(QosKind.STREAM))
    for rig in rigs:
        rigs[rig]['proc'].wait_for_output(rf'/{rig}/release_node +running', timeout=30)
    assert wait_until(lambda: all(r['sources'] for r in rigs.values()), 60), rigs
    # Each rig's IMU stream carries its own board's samples only.
    for rig in rigs.values():
        assert rig['sources'] == {rig['boot_id']}, rigs

    client = ros_node.node.create_client(Trigger, '/rig_a/controller/arm')
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(Trigger.Request())
    assert wait_until(future.done, 30) and future.result().success, future.result()
    assert wait_until(lambda: info(rigs['rig_a']['url'])['pump_duty'] > 0.0, 5)
    assert info(rigs['rig_b']['url'])['pump_duty'] == 0.0
    for rig in rigs.values():
        rig['proc'].popen.send_signal(signal.SIGINT)
    for rig in rigs.values():
        assert rig['proc'].supervised.wait(60) == 0, rig['proc'].output()


def test_a_trial_runs_in_a_namespaced_sim_graph(launcher, tmp_path):
    # The trial runner sets the controller's parameters and the controller the sim board's
    # through their parameter services: named relatively, they resolve in the namespace.
    lab, log_dir = start_lab(launcher, tmp_path, 'sgi_lab', 'sim', 'plant:=scripted',
                             f'output_dir:={tmp_path / "bags"}', 'namespace:=/sim_b')
    assert wait_until(lambda: 'sim_node ready' in node_logs(log_dir).get('sim_b_sim_node', ''),
                      120), node_logs(log_dir)
    trial = launcher.start([executable('sgi_release', 'trial'), '--ballast', '2', '--mode',
                            'threshold', '--omega-start-dps', '70', '--placement', 'onboard',
                            '--output-dir', str(tmp_path / 'trial'), '--ros-args', '-r',
                            '__ns:=/sim_b', '-p', 'use_sim_time:=true'], name='trial')
    assert trial.supervised.wait(240) == 0, trial.output()[-3000:]
    assert list((tmp_path / 'bags').rglob('*.mcap')), node_logs(log_dir)
    lab.popen.send_signal(signal.SIGINT)
    assert lab.supervised.wait(60) == 0, lab.output()
