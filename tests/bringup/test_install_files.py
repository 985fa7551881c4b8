"""The install files agree: every rosdep key of the package.xml files resolves (the ROS
database's keys this project uses, or ros_ws/rosdep.yaml), the lab's pip file pins what
requirements.txt pins, and the README's lab install names both files."""

from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest
import yaml

pytestmark = pytest.mark.unit

TOP = Path(__file__).resolve().parents[2]
SRC = TOP / 'ros_ws' / 'src'
# Keys of ros/rosdistro (rosdep/python.yaml) with an Ubuntu apt package, as checked there.
ROSDISTRO_PYTHON_KEYS = {'python3-numpy', 'python3-yaml', 'python3-requests',
                         'python3-matplotlib', 'python3-numba', 'python3-pytest'}
# ROS packages of Jazzy (apt ros-jazzy-*) the workspace depends on.
ROS_PACKAGES = {'rclpy', 'ament_index_python', 'builtin_interfaces', 'rcl_interfaces',
                'sensor_msgs', 'std_msgs', 'std_srvs', 'diagnostic_msgs', 'geometry_msgs',
                'rosgraph_msgs', 'ros2launch'}
DEPENDS = ('depend', 'exec_depend', 'build_depend', 'test_depend')


def pins(path: Path) -> dict[str, str]:
    found = {}
    for line in path.read_text().splitlines():
        line = line.split('#')[0].strip()
        if '==' in line:
            name, version = line.split('==')
            found[re.sub(r'\[.*\]', '', name).lower()] = version
    return found


def test_every_rosdep_key_resolves():
    local = set(yaml.safe_load((TOP / 'ros_ws' / 'rosdep.yaml').read_text()))
    workspace = {p.name for p in SRC.iterdir() if (p / 'package.xml').is_file()}
    unknown = []
    for package_xml in sorted(SRC.glob('*/package.xml')):
        root = ET.parse(package_xml).getroot()
        for kind in DEPENDS:
            for element in root.iter(kind):
                key = element.text.strip()
                if key not in ROSDISTRO_PYTHON_KEYS | ROS_PACKAGES | local | workspace:
                    unknown.append(f'{package_xml.parent.name}: {kind} {key}')
    assert not unknown


def test_lab_pip_file_pins_what_requirements_pins():
    lab, full = pins(TOP / 'requirements-lab.txt'), pins(TOP / 'requirements.txt')
    assert lab and all(full.get(name) == version for name, version in lab.items()), lab
    # Nothing of ROS or numpy from pip on the lab machine: apt's are used.
    assert not [name for name in lab if name.startswith('ros-') or name in ('numpy', 'numba')]


def test_readme_lab_install_uses_both_files_and_no_user_pip():
    readme = (TOP / 'README.md').read_text()
    lab = readme[readme.index('## In the lab'):]
    assert 'ros_ws/rosdep.yaml' in lab and 'requirements-lab.txt' in lab
    assert '--system-site-packages' in lab
    assert 'pip install --user' not in readme


def test_live_view_yaml_equals_the_declared_defaults():
    from sgi_bringup.live_view import PARAMETERS
    from sgi_common.params import defaults

    shipped = yaml.safe_load((SRC / 'sgi_bringup' / 'config' / 'live_view_node.yaml').read_text())
    assert shipped['/**']['ros__parameters'] == defaults(PARAMETERS)
