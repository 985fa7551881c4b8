"""The boards' tokens stay secret through a whole lab trial, each node its own process.

The emulators require tokens (given with --token-file), the bridge reads its token from a
token file, the release node from $SGI_RELEASE_TOKEN. Then: no parameter of any node
holds a token (list + get through the parameter services), nothing on /parameter_events
does, no process has it on its command line or in its output, and the trial's bag (which
records every topic, /rosout and /parameter_events included) holds it nowhere.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from fixtures.devices import write_token_file
from fixtures.lab_graph import LabGraph
from fixtures.processes import ProcessLauncher, wait_until
from fixtures.ros import SpinningNode
from fixtures.timeouts import scaled
import pytest

pytestmark = pytest.mark.ros

INTRUDER_TOKEN = 'intruder-Tk-4b7e1d9c-SECRET'
RELEASE_TOKEN = 'release-Tk-93a0f6e2-SECRET'
TOKENS = (INTRUDER_TOKEN.encode(), RELEASE_TOKEN.encode())
NODES = ('bridge_node', 'release_node', 'controller_node', 'recorder_node')


def _leaks(data: bytes | str) -> list[bytes]:
    raw = data.encode() if isinstance(data, str) else bytes(data)
    return [t for t in TOKENS if t in raw]


@dataclass
class SecretRig:
    graph: LabGraph
    launcher: ProcessLauncher
    parameter_events: list
    token_files: tuple[Path, Path]


@pytest.fixture(scope='module')
def secret_rig(tmp_path_factory) -> Iterator[SecretRig]:
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.qos import qos_profile_parameter_events

    work = tmp_path_factory.mktemp('secret_rig')
    launcher = ProcessLauncher(work)
    spinning = SpinningNode('secret_rig_observer')
    events: list = []
    # Subscribed before any node starts: what the nodes send at start-up is captured as far
    # as discovery allows (the in-process test below captures it for certain).
    spinning.node.create_subscription(ParameterEvent, '/parameter_events', events.append,
                                      qos_profile_parameter_events, raw=True)
    intruder_file = write_token_file(work, INTRUDER_TOKEN, 'intruder.token')
    release_file = write_token_file(work, RELEASE_TOKEN, 'release.token')
    graph = LabGraph(launcher, spinning, work / 'bags')
    try:
        proc = launcher.ros_run('sgi_bridge', 'release_emulator', '--seed', '7',
                                '--token-file', str(release_file))
        graph.release_url = proc.wait_for_output(r'LISTENING (http://\S+)', 60.0).group(1)
        graph.procs['release_emulator'] = proc
        proc = launcher.ros_run(
            'sgi_bridge', 'intruder_emulator', '--motion', 'scripted', '--rate-hz', '500',
            '--release-board', graph.release_url, '--seed', '11',
            '--token-file', str(intruder_file), '--release-token-file', str(release_file))
        graph.intruder_url = proc.wait_for_output(r'LISTENING (http://\S+)', 60.0).group(1)
        graph.procs['intruder_emulator'] = proc
        graph.procs['bridge_node'] = launcher.ros_run(
            'sgi_bridge', 'bridge_node',
            params={'device_url': graph.intruder_url, 'token_file': str(intruder_file)})
        graph.procs['controller_node'] = launcher.ros_run(
            'sgi_control', 'controller_node',
            params={'placement': 'offboard', 'imu_silence_timeout_s': 1.0})
        # Every topic, /rosout and /parameter_events too: the bag must not hold the token
        # whatever a node logs or announces.
        graph.procs['recorder_node'] = launcher.ros_run(
            'sgi_recording', 'recorder_node',
            params={'output_dir': str(graph.bag_dir), 'subscription_depth': 10000,
                    'record_all': True, 'exclude_topics': ['/none'],
                    'discovery_period_s': 0.2})
        graph.procs['release_node'] = launcher.ros_run(
            'sgi_release', 'release_node', params={'device_url': graph.release_url},
            env={'SGI_RELEASE_TOKEN': RELEASE_TOKEN})
        graph.procs['release_node'].wait_for_output('release node ready', timeout=60.0)
        graph.procs['bridge_node'].wait_for_output('intruder link up', timeout=60.0)
        yield SecretRig(graph, launcher, events, (intruder_file, release_file))
    finally:
        launcher.stop_all()
        spinning.close()


def test_a_trial_leaves_the_token_nowhere(secret_rig: SecretRig, tmp_path):
    from mcap.reader import make_reader
    from sgi_release.summary import read_summary_json

    rig = secret_rig
    out = tmp_path / 'runs'
    trial = rig.launcher.ros_run(
        'sgi_release', 'trial', '--ballast', '2', '--mode', 'threshold',
        '--omega-start-dps', '70', '--placement', 'offboard', '--output-dir', str(out),
        '--trial-id', 'secret', '--settle-omega-dps', '5', '--settle-time-s', '0.3',
        '--timeout-s', '5', '--step-timeout-s', '20')
    assert trial.popen.wait(timeout=scaled(120)) == 0, trial.output()[-4000:]
    summary = read_summary_json(out / 'secret.json')
    assert summary['outcome'] == 'ok', summary
    bag = Path(summary['bag'])

    # The bag: every message's serialized bytes and every metadata record.
    topics_seen: dict[str, int] = {}
    (mcap_path,) = bag.glob('*.mcap')
    with open(mcap_path, 'rb') as stream:
        reader = make_reader(stream)
        for _schema, channel, message in reader.iter_messages():
            topics_seen[channel.topic] = topics_seen.get(channel.topic, 0) + 1
            assert not _leaks(message.data), channel.topic
        stream.seek(0)
        for record in make_reader(stream).iter_metadata():
            assert not _leaks(repr(record.metadata)), record.name
    assert {'/imu/data_raw', '/rosout', '/diagnostics'} <= set(topics_seen), topics_seen
    assert not _leaks((bag / 'metadata.yaml').read_bytes())
    assert not _leaks((out / 'secret.json').read_bytes())

    # /parameter_events as the observer received it (the recorder's own too, in the bag).
    assert wait_until(lambda: len(rig.parameter_events) > 0, 10)
    assert all(not _leaks(raw) for raw in rig.parameter_events)

    # Command lines and outputs of every process, the trial included.
    for name, proc in [*rig.graph.procs.items(), ('trial', trial)]:
        cmdline = Path(f'/proc/{proc.pid}/cmdline')
        if cmdline.exists():
            assert not _leaks(cmdline.read_bytes()), name
        assert not _leaks(proc.output()), name
    assert 'token: file ' in rig.graph.procs['bridge_node'].output()
    assert 'token: $SGI_RELEASE_TOKEN' in rig.graph.procs['release_node'].output()


def test_no_parameter_of_any_node_holds_the_token(secret_rig: SecretRig):
    from rcl_interfaces.srv import GetParameters, ListParameters

    graph = secret_rig.graph
    for node in NODES:
        names = graph.call(ListParameters, f'/{node}/list_parameters').result.names
        assert names, node
        assert 'token' not in names and 'http.token' not in names, node
        request = GetParameters.Request()
        request.names = list(names)
        values = graph.call(GetParameters, f'/{node}/get_parameters', request).values
        assert len(values) == len(names)
        assert all(not _leaks(repr(v)) for v in values), node
        if node in ('bridge_node', 'release_node'):
            request.names = ['token']
            values = graph.call(GetParameters, f'/{node}/get_parameters', request).values
            # Nothing, or PARAMETER_NOT_SET: there is no such parameter to read.
            assert all(v.type == 0 for v in values), values


def test_device_url_and_token_file_are_read_only_at_run_time(secret_rig: SecretRig, tmp_path):
    """A release node whose device_url could be changed at run time sent its bearer token to
    whatever host was named; both nodes now refuse the change."""
    graph = secret_rig.graph
    elsewhere = 'http://127.0.0.1:9'
    for node in ('bridge_node', 'release_node'):
        result = graph.set_parameter(node, 'device_url', elsewhere)
        assert not result.successful, node
        result = graph.set_parameter(node, 'token_file', str(tmp_path / 'other.token'))
        assert not result.successful, node
    assert not any(elsewhere in proc.output() for proc in graph.procs.values())


def _exit_line(proc, timeout: float = 30.0) -> tuple[int, list[str]]:
    assert wait_until(lambda: proc.popen.poll() is not None, scaled(timeout)), proc.output()
    lines = [line for line in proc.output().splitlines() if line.strip()]
    return proc.popen.returncode, lines


@pytest.mark.parametrize('package, executable, name', [
    ('sgi_bridge', 'bridge_node', 'token'),
    ('sgi_release', 'release_node', 'token'),
    ('sgi_sim', 'sim_node', 'http.token')])
def test_a_token_parameter_is_refused_at_start_with_what_to_do(package, executable, name,
                                                               launcher):
    proc = launcher.ros_run(package, executable, params={name: INTRUDER_TOKEN})
    code, lines = _exit_line(proc)
    assert code == 2, lines
    assert len(lines) == 1 and lines[0].startswith(f'{executable}: refusing to start: ')
    assert f"'{name}' was removed" in lines[0] and 'token_file:=PATH' in lines[0]
    assert INTRUDER_TOKEN not in proc.output()


def test_a_token_file_others_can_read_is_refused_with_its_name(launcher, tmp_path):
    path = write_token_file(tmp_path, RELEASE_TOKEN)
    path.chmod(0o644)
    proc = launcher.ros_run('sgi_release', 'release_node',
                            params={'token_file': str(path), 'device_url': 'http://127.0.0.1:9'})
    code, lines = _exit_line(proc)
    assert code == 2 and len(lines) == 1, lines
    assert str(path) in lines[0] and 'chmod 600' in lines[0]
    assert RELEASE_TOKEN not in proc.output()


def test_emulator_token_file_checked_and_not_combined_with_token(launcher, tmp_path):
    shared = write_token_file(tmp_path, RELEASE_TOKEN)
    shared.chmod(0o640)
    proc = launcher.ros_run('sgi_bridge', 'release_emulator', '--token-file', str(shared))
    code, lines = _exit_line(proc)
    assert code == 2 and str(shared) in lines[-1] and 'chmod 600' in lines[-1], lines
    shared.chmod(0o600)
    proc = launcher.ros_run('sgi_bridge', 'intruder_emulator', '--token', 'x',
                            '--token-file', str(shared))
    code, lines = _exit_line(proc)
    assert code == 2 and 'not both' in lines[-1], lines
    assert RELEASE_TOKEN not in proc.output()


def test_start_up_parameter_events_carry_no_token(tmp_path):
    """In one process (one DDS participant), so the observer certainly hears what the nodes
    announce while they declare their parameters: the old token parameter's value went out
    on /parameter_events right there."""
    from rcl_interfaces.msg import ParameterEvent
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_parameter_events
    from sgi_bridge.emulator import (
        IntruderEmulator,
        IntruderEmulatorConfig,
        ReleaseEmulator,
        ReleaseEmulatorConfig,
    )

    intruder = IntruderEmulator(IntruderEmulatorConfig(token=INTRUDER_TOKEN)).start()
    release = ReleaseEmulator(ReleaseEmulatorConfig(token=RELEASE_TOKEN)).start()
    params = tmp_path / 'params.yaml'
    intruder_file = write_token_file(tmp_path, INTRUDER_TOKEN, 'i.token')
    release_file = write_token_file(tmp_path, RELEASE_TOKEN, 'r.token')
    params.write_text(
        f'bridge_node:\n  ros__parameters:\n    device_url: {intruder.url}\n'
        f'    token_file: {intruder_file}\n'
        f'release_node:\n  ros__parameters:\n    device_url: {release.url}\n'
        f'    token_file: {release_file}\n')
    rclpy.init(args=['--ros-args', '--params-file', str(params)])
    nodes = []
    try:
        from sgi_bridge.bridge_node import BridgeNode
        from sgi_release.release_node import ReleaseNode

        observer = rclpy.create_node('start_up_observer')
        events: list[bytes] = []
        observer.create_subscription(ParameterEvent, '/parameter_events', events.append,
                                     qos_profile_parameter_events, raw=True)
        nodes = [observer, BridgeNode(), ReleaseNode()]
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)

        def heard(name: str) -> bool:
            executor.spin_once(timeout_sec=0.05)
            return any(name.encode() in raw and b'device_url' in raw for raw in events)

        # The start-up declarations of both nodes were heard: the check below can fail.
        assert wait_until(lambda: heard('bridge_node') and heard('release_node'), 20)
        # A parameter's start value is in these events (so a token parameter's would be).
        assert any(intruder.url.encode() in raw for raw in events)
        assert any(str(intruder_file).encode() in raw for raw in events)
        assert all(not _leaks(raw) for raw in events)
        executor.shutdown()
    finally:
        for node in reversed(nodes):
            if hasattr(node, 'before_shutdown'):
                node.before_shutdown(None)
            node.destroy_node()
        rclpy.try_shutdown()
        intruder.stop()
        release.stop()
