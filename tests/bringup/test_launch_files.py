"""The shipped launch files name only what exists, and the reader refuses what it does not
know (there is no launch package here: this is what stands in for ``ros2 launch``)."""

from pathlib import Path
import re

import pytest
from sgi_bringup.launch_file import LaunchFileError, find_package_prefix, read_launch_file
import yaml

pytestmark = pytest.mark.unit

TOP = Path(__file__).resolve().parents[2]
SRC = TOP / 'ros_ws' / 'src'
LAUNCH = SRC / 'sgi_bringup' / 'launch'
GRAPHS = {'lab.launch.xml': {'bridge_node', 'controller_node', 'recorder_node', 'release_node'},
          'sim.launch.xml': {'sim_node', 'controller_node', 'recorder_node'}}


def console_scripts(package: str) -> set[str]:
    text = (SRC / package / 'setup.py').read_text()
    return set(re.findall(r"'(\w+) = [\w.]+:\w+'", text))


@pytest.mark.parametrize('name', sorted(GRAPHS))
def test_every_node_executable_and_parameter_file_exists(name):
    installed = find_package_prefix('sgi_bringup') / 'share' / 'sgi_bringup' / 'launch' / name
    assert installed.resolve() == (LAUNCH / name).resolve(), 'not installed by setup.py'
    nodes = read_launch_file(installed)
    assert {node.name for node in nodes} == GRAPHS[name]
    for node in nodes:
        assert node.executable in console_scripts(node.package), node
        assert node.executable_path().is_file()
        assert len(node.params_files) == 1, node
        shipped = node.params_files[0]
        # The installed file is the package's own config/<node>.yaml ...
        assert shipped.resolve() == (SRC / node.package / 'config' / shipped.name).resolve()
        # ... keyed so that any node name in any namespace reads it.
        assert list(yaml.safe_load(shipped.read_text())) == ['/**'], shipped
        assert node.env['ROS_DOMAIN_ID'].isdigit()
        assert node.namespace == '/'


def test_arguments_reach_the_command_lines(tmp_path):
    nodes = {node.name: node for node in read_launch_file(
        LAUNCH / 'lab.launch.xml', {'namespace': 'rig_b', 'domain': '77',
                                    'intruder_url': 'http://127.0.0.1:9', 'release': 'false'})}
    assert set(nodes) == {'bridge_node', 'controller_node', 'recorder_node'}
    bridge = nodes['bridge_node']
    assert bridge.fqn == '/rig_b/bridge_node' and bridge.env['ROS_DOMAIN_ID'] == '77'
    argv = bridge.argv()
    assert argv[argv.index('--params-file') + 1].endswith('sgi_bridge/config/bridge_node.yaml')
    assert argv[-2:] == ['-p', 'device_url:=http://127.0.0.1:9']
    assert ['-r', '__ns:=/rig_b'] == argv[argv.index('__ns:=/rig_b') - 1:][:2]


@pytest.mark.parametrize('body, message', [
    ('<include file="x.launch.xml"/>', 'not supported'),
    ('<node pkg="sgi_bridge" exec="bridge_node" launch-prefix="gdb"/>', 'launch-prefix'),
    ('<node pkg="sgi_bridge" exec="bridge_node"><param from="/no/such.yaml"/></node>',
     'does not exist'),
    ('<node pkg="sgi_bridge" exec="bridge_node" name="$(anon x)"/>', 'not supported'),
    ('<node pkg="sgi_bridge" exec="bridge_node" if="maybe"/>', 'not true or false'),
    ('<arg name="needed"/>', 'required'),
    ('<node pkg="no_such_pkg" exec="x"/>', 'not in AMENT_PREFIX_PATH'),
])
def test_the_reader_refuses_what_it_does_not_know(tmp_path, body, message):
    path = tmp_path / 'bad.launch.xml'
    path.write_text(f'<launch>{body}</launch>')
    with pytest.raises(LaunchFileError, match=re.escape(message)):
        read_launch_file(path)


def test_an_unknown_or_malformed_argument_is_refused():
    with pytest.raises(LaunchFileError, match='no launch argument nmespace'):
        read_launch_file(LAUNCH / 'lab.launch.xml', {'nmespace': '/rig_a'})
    from sgi_bringup.launch_file import parse_cli_args

    with pytest.raises(LaunchFileError, match='not name:=value'):
        parse_cli_args(['namespace=/rig_a'])
