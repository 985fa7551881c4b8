"""The colcon install tree is what a lab's `ros2 run` would use, the cores stay ROS-free, and
the code and docs say what things are (no internal work-item labels, no unversioned run files).
"""

import os
from pathlib import Path
import re
import subprocess
import sys

from ament_index_python.packages import get_package_share_directory, get_packages_with_prefixes
from fixtures.processes import executable
import pytest

TOP = Path(__file__).resolve().parents[1]
PACKAGES = ['sgi_analysis', 'sgi_bridge', 'sgi_bringup', 'sgi_common', 'sgi_control', 'sgi_dem',
            'sgi_recording', 'sgi_release', 'sgi_sim']
# Files allowed to import rclpy or message packages: the nodes and the conversion layers,
# and sgi_common's ROS layer (the package sgi_common.ros).
ROS_LAYER_SUFFIXES = ('_node.py', 'ros_conv.py', 'ros_util.py')
ROS_LAYER_PACKAGES = ('sgi_common/ros',)


def _console_scripts(package: str) -> list[str]:
    text = (TOP / 'ros_ws' / 'src' / package / 'setup.py').read_text()
    names = []
    for line in text.splitlines():
        line = line.strip().strip(',').strip("'")
        if ' = ' in line and ':' in line and not line.startswith(('package_name', 'name')):
            names.append(line.split(' = ')[0])
    return names


def test_ament_index_finds_every_package():
    found = get_packages_with_prefixes()
    for package in PACKAGES:
        assert package in found, f'{package} not in the ament index'
        prefix = Path(found[package])
        assert prefix == TOP / 'ros_ws' / 'install' / package
        share = Path(get_package_share_directory(package))
        assert (share / 'package.xml').is_file()


@pytest.mark.parametrize('package', [p for p in PACKAGES if p != 'sgi_common'])
def test_console_scripts_installed_where_ros2_run_looks(package):
    scripts = _console_scripts(package)
    assert scripts, f'{package} declares no console scripts'
    for name in scripts:
        path = executable(package, name)
        assert os.access(path, os.X_OK)
        shebang = path.read_text().splitlines()[0]
        assert shebang == f'#!{sys.executable}' or Path(shebang[2:]).resolve() == Path(
            sys.executable).resolve(), shebang


def _core_modules() -> list[str]:
    modules = []
    for package in PACKAGES:
        root = TOP / 'ros_ws' / 'src' / package / package
        for path in sorted(root.rglob('*.py')):
            if path.name.endswith(ROS_LAYER_SUFFIXES) or any(
                    layer in path.relative_to(root.parent).as_posix()
                    for layer in ROS_LAYER_PACKAGES):
                continue
            rel = path.relative_to(root.parent).with_suffix('')
            parts = list(rel.parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            modules.append('.'.join(parts))
    return modules


BLOCK_ROS = """
import importlib, importlib.abc, sys
BLOCKED = ('rclpy', 'sensor_msgs', 'std_msgs', 'std_srvs', 'geometry_msgs',
           'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'rcl_interfaces')
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError(f'core module imported ROS package {name}')
        return None
sys.meta_path.insert(0, Block())
for module in sys.argv[1:]:
    importlib.import_module(module)
print('ok', len(sys.argv) - 1)
"""


def test_core_modules_import_without_ros():
    modules = _core_modules()
    result = subprocess.run([sys.executable, '-c', BLOCK_ROS, *modules],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]


# Internal work-item labels ("task A", "E2's scene", "D1's rule", "issue 9") mean nothing to a
# reader of the code or docs; say what the thing is instead.
LABEL_PATTERNS = (
    re.compile(r'\b[Tt]asks? [A-F]\b'),
    re.compile(r'\b[A-F][0-9]\b'),
    re.compile(r'\b(?:[Ii]ssue|[Tt]ask|[Ii]tem|[Tt]icket) #?[0-9]+\b'),
)
# A run's output (runs/ is not versioned) cited as a file in the docs' text cannot be looked
# up; a command in a code block may still write there.
RUN_FILE = re.compile(r'\bruns/\S*\.(?:npz|py|json|log|txt|csv|mcap)\b')
TEXT_SUFFIXES = ('.py', '.md', '.yaml', '.yml', '.sh', '.xml', '.cfg', '.toml', '.txt')


def _text_files() -> list[Path]:
    files = [TOP / 'README.md']
    for folder in ('ros_ws/src', 'docs', 'bench', 'scripts', 'tests'):
        files += [path for path in sorted((TOP / folder).rglob('*'))
                  if path.suffix in TEXT_SUFFIXES and path.is_file()
                  and '__pycache__' not in path.parts]
    # This file spells the labels out to test the patterns.
    return [path for path in files if path != Path(__file__).resolve()]


@pytest.mark.unit
def test_no_work_item_labels_in_code_and_docs():
    found = []
    for path in _text_files():
        for number, line in enumerate(path.read_text(errors='replace').splitlines(), 1):
            for pattern in LABEL_PATTERNS:
                for match in pattern.finditer(line):
                    found.append(f'{path.relative_to(TOP)}:{number}: {match.group(0)!r} in '
                                 f'{line.strip()[:100]!r}')
    assert len(_text_files()) > 100, 'the scan found almost no files'
    assert not found, 'work-item labels (say what the thing is instead):\n  ' + \
        '\n  '.join(found)


@pytest.mark.unit
def test_docs_cite_no_unversioned_run_files():
    found = []
    for path in [TOP / 'README.md', *sorted((TOP / 'docs').rglob('*.md'))]:
        in_code = False
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if line.lstrip().startswith('```'):
                in_code = not in_code
            if in_code:
                continue
            found += [f'{path.relative_to(TOP)}:{number}: {m.group(0)}'
                      for m in RUN_FILE.finditer(line)]
    assert not found, 'files under runs/ are not in the repository:\n  ' + '\n  '.join(found)


@pytest.mark.unit
def test_the_label_patterns_catch_labels_and_spare_condition_names():
    hits = ["task A's emulators", "E2's DEM scene", "D1's rule", 'issue 9', 'Task B']
    spared = ['b2 threshold 70', 'b0-off-wall', 'e0 = 0', 'd2 = dx * dx', 'the task of a node']
    for text in hits:
        assert any(p.search(text) for p in LABEL_PATTERNS), text
    for text in spared:
        assert not any(p.search(text) for p in LABEL_PATTERNS), text
