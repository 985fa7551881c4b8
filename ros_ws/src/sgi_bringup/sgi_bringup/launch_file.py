"""Read the project's ROS 2 launch XML files without the launch package (ROS-free).

The lab starts its graph with ``ros2 launch sgi_bringup lab.launch.xml``; a pip install has
no launch package, so ``sgi_lab`` reads the same files with this module and starts the same
processes (one source of truth). It understands the subset of the launch XML format the
shipped files use and refuses anything else with the element and attribute named, so a
file that reads here means the same to ``ros2 launch``:

- ``<arg name default description>``; values given as ``name:=value``;
- ``<set_env name value>`` (at the top level it applies to every node after it; in a
  ``<group>`` only inside the group), ``<group if unless>``;
- ``<node pkg exec name namespace output respawn respawn_delay args if unless>`` with
  ``<param from>`` (a parameter file: ``--params-file``), ``<param name value>``
  (``-p name:=value``) and ``<remap from to>``;
- substitutions ``$(var NAME)``, ``$(env NAME [DEFAULT])``, ``$(find-pkg-share PKG)``.

Packages are found the way ``ros2 run`` finds them: the first prefix of
``AMENT_PREFIX_PATH`` holding ``share/ament_index/resource_index/packages/<pkg>``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import xml.etree.ElementTree as ET

from sgi_common.errors import SgiError

__all__ = ['LaunchFileError', 'NodeLaunch', 'find_package_prefix', 'parse_cli_args',
           'read_launch_file']

_SUBSTITUTION = re.compile(r'\$\(([a-z-]+)((?:\s+[^()\s]+)*)\s*\)')
_TRUE = frozenset({'true', '1'})
_FALSE = frozenset({'false', '0'})
# Attributes of each element this reader understands (a subset of the launch XML schema).
_ATTRIBUTES = {
    'launch': {'version'},
    'arg': {'name', 'default', 'description'},
    'set_env': {'name', 'value', 'if', 'unless'},
    'group': {'if', 'unless', 'scoped'},
    'node': {'pkg', 'exec', 'name', 'namespace', 'output', 'respawn', 'respawn_delay', 'args',
             'if', 'unless'},
    'param': {'name', 'value', 'from'},
    'remap': {'from', 'to'},
}
_NAME_ARG = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


class LaunchFileError(SgiError):
    """A launch file or a launch argument this reader cannot take; the message says which."""


def find_package_prefix(package: str, env: Mapping[str, str] | None = None) -> Path:
    """The install prefix of ``package`` from ``AMENT_PREFIX_PATH`` (as the ament index)."""
    env = os.environ if env is None else env
    for prefix in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
                       / package).is_file():
            return Path(prefix)
    raise LaunchFileError(f'package {package!r} is not in AMENT_PREFIX_PATH (is the '
                          'workspace built and its setup.bash sourced?)')


@dataclass(frozen=True)
class NodeLaunch:
    """One ``<node>`` of a launch file with every substitution resolved."""

    package: str
    executable: str
    name: str
    namespace: str  # '/' or '/rig_a'
    params_files: tuple[Path, ...] = ()
    params: tuple[tuple[str, str], ...] = ()  # (name, value as written), in file order
    remaps: tuple[tuple[str, str], ...] = ()
    args: tuple[str, ...] = ()
    env: Mapping[str, str] = field(default_factory=dict)  # set_env in force for it
    respawn: bool = False
    respawn_delay_s: float = 0.0

    @property
    def fqn(self) -> str:
        """The fully qualified node name, e.g. ``/rig_a/bridge_node``."""
        return f'{self.namespace.rstrip("/")}/{self.name}'

    def executable_path(self, env: Mapping[str, str] | None = None) -> Path:
        """``<prefix>/lib/<package>/<executable>``: the file ``ros2 run`` would start."""
        path = find_package_prefix(self.package, env) / 'lib' / self.package / self.executable
        if not path.is_file():
            raise LaunchFileError(f'{self.fqn}: {self.package}/{self.executable} is not '
                                  f'installed ({path} missing)')
        return path

    def argv(self, env: Mapping[str, str] | None = None) -> list[str]:
        """The command line: executable, args, then the ROS arguments of the node."""
        ros = ['--ros-args', '-r', f'__node:={self.name}']
        if self.namespace != '/':
            ros += ['-r', f'__ns:={self.namespace}']
        for path in self.params_files:
            ros += ['--params-file', str(path)]
        for name, value in self.params:
            # rcl parses the value as YAML; an empty one must be written as a quoted string.
            ros += ['-p', f'{name}:={value if value != "" else chr(39) * 2}']
        for source, target in self.remaps:
            ros += ['-r', f'{source}:={target}']
        return [str(self.executable_path(env)), *self.args, *ros]


def parse_cli_args(items: Sequence[str]) -> dict[str, str]:
    """``['name:=value', ...]`` -> ``{name: value}``; a malformed item raises."""
    values: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(':=')
        if not sep or not _NAME_ARG.match(name):
            raise LaunchFileError(f'launch argument {item!r} is not name:=value')
        if name in values:
            raise LaunchFileError(f'launch argument {name!r} given twice')
        values[name] = value
    return values


def read_launch_file(path: Path, args: Mapping[str, str] | None = None,
                     env: Mapping[str, str] | None = None) -> list[NodeLaunch]:
    """Every node ``path`` starts with ``args`` (``{name: value}``), in file order.

    ``env``: the environment for ``$(env ...)`` and the package prefixes (default: this
    process's). An unknown argument, a missing required one, an element, attribute or
    substitution this reader does not know, and a node whose executable is not installed,
    raise :class:`LaunchFileError`.
    """
    env = dict(os.environ if env is None else env)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as error:
        raise LaunchFileError(f'{path}: cannot read the launch file: {error}') from None
    reader = _Reader(Path(path), dict(args or {}), env)
    if root.tag != 'launch':
        raise LaunchFileError(f'{path}: the root element is <{root.tag}>, not <launch>')
    reader.check_attributes(root)
    nodes = reader.block(root, {})
    unused = set(reader.given) - set(reader.declared)
    if unused:
        raise LaunchFileError(f'{path}: no launch argument {", ".join(sorted(unused))} '
                              f'(declared: {", ".join(reader.declared) or "none"})')
    return nodes


class _Reader:
    def __init__(self, path: Path, given: dict[str, str], env: dict[str, str]) -> None:
        self.path = path
        self.given = given
        self.env = env
        self.values: dict[str, str] = {}
        self.declared: list[str] = []

    def where(self, element: ET.Element) -> str:
        return f'{self.path}: <{element.tag}>'

    def check_attributes(self, element: ET.Element) -> None:
        known = _ATTRIBUTES.get(element.tag)
        if known is None:
            raise LaunchFileError(f'{self.where(element)} is not supported here')
        extra = set(element.attrib) - known
        if extra:
            raise LaunchFileError(f'{self.where(element)}: attribute(s) '
                                  f'{", ".join(sorted(extra))} not supported here')

    def substitute(self, text: str, element: ET.Element) -> str:
        def one(match: re.Match) -> str:
            kind, rest = match.group(1), match.group(2).split()
            if kind == 'var' and len(rest) == 1:
                if rest[0] not in self.values:
                    raise LaunchFileError(f'{self.where(element)}: $(var {rest[0]}) used '
                                          'before its <arg>')
                return self.values[rest[0]]
            if kind == 'env' and len(rest) in (1, 2):
                if rest[0] in self.env:
                    return self.env[rest[0]]
                if len(rest) == 2:
                    return rest[1]
                raise LaunchFileError(f'{self.where(element)}: environment variable '
                                      f'{rest[0]} is not set')
            if kind == 'find-pkg-share' and len(rest) == 1:
                return str(find_package_prefix(rest[0], self.env) / 'share' / rest[0])
            raise LaunchFileError(f'{self.where(element)}: substitution {match.group(0)!r} '
                                  'not supported here')

        result = _SUBSTITUTION.sub(one, text)
        if '$(' in result:
            raise LaunchFileError(f'{self.where(element)}: cannot resolve {text!r}')
        return result

    def attr(self, element: ET.Element, name: str, default: str | None = None) -> str:
        if name not in element.attrib:
            if default is None:
                raise LaunchFileError(f'{self.where(element)}: attribute {name} missing')
            return default
        return self.substitute(element.attrib[name], element)

    def flag(self, element: ET.Element, name: str, default: bool) -> bool:
        text = self.attr(element, name, 'true' if default else 'false').strip().lower()
        if text in _TRUE:
            return True
        if text in _FALSE:
            return False
        raise LaunchFileError(f'{self.where(element)}: {name}={text!r} is not true or false')

    def active(self, element: ET.Element) -> bool:
        if 'if' in element.attrib and not self.flag(element, 'if', True):
            return False
        return not ('unless' in element.attrib and self.flag(element, 'unless', False))

    def block(self, parent: ET.Element, env: dict[str, str]) -> list[NodeLaunch]:
        nodes: list[NodeLaunch] = []
        for element in parent:
            if not isinstance(element.tag, str):
                continue  # a comment or processing instruction
            self.check_attributes(element)
            if element.tag == 'arg':
                self.argument(element)
            elif not self.active(element):
                continue
            elif element.tag == 'set_env':
                env[self.attr(element, 'name')] = self.attr(element, 'value')
            elif element.tag == 'group':
                scoped = self.flag(element, 'scoped', True)
                nodes += self.block(element, dict(env) if scoped else env)
            elif element.tag == 'node':
                nodes.append(self.node(element, env))
            else:
                raise LaunchFileError(f'{self.where(element)} is not allowed in '
                                      f'<{parent.tag}>')
        return nodes

    def argument(self, element: ET.Element) -> None:
        name = element.attrib.get('name', '')
        if not _NAME_ARG.match(name) or name in self.values:
            raise LaunchFileError(f'{self.where(element)}: bad or repeated name {name!r}')
        self.declared.append(name)
        if name in self.given:
            self.values[name] = self.given[name]
        elif 'default' in element.attrib:
            self.values[name] = self.substitute(element.attrib['default'], element)
        else:
            raise LaunchFileError(f'{self.path}: launch argument {name} is required '
                                  f'({name}:=...)')

    def node(self, element: ET.Element, env: dict[str, str]) -> NodeLaunch:
        package = self.attr(element, 'pkg')
        executable = self.attr(element, 'exec')
        name = self.attr(element, 'name', executable)
        namespace = '/' + self.attr(element, 'namespace', '/').strip('/')
        if not _NAME_ARG.match(name):
            raise LaunchFileError(f'{self.where(element)}: node name {name!r} is not a ROS '
                                  'node name')
        if any(not _NAME_ARG.match(part) for part in namespace.strip('/').split('/')
               if namespace != '/'):
            raise LaunchFileError(f'{self.where(element)} {name}: namespace {namespace!r} '
                                  'is not a ROS namespace')
        delay = self.attr(element, 'respawn_delay', '0')
        try:
            delay_s = float(delay)
        except ValueError:
            delay_s = -1.0
        if not delay_s >= 0.0:
            raise LaunchFileError(f'{self.where(element)} {name}: respawn_delay {delay!r} '
                                  'is not a time >= 0 s')
        files: list[Path] = []
        params: list[tuple[str, str]] = []
        remaps: list[tuple[str, str]] = []
        for child in element:
            if not isinstance(child.tag, str):
                continue
            self.check_attributes(child)
            if child.tag == 'param' and 'from' in child.attrib:
                if set(child.attrib) != {'from'}:
                    raise LaunchFileError(f'{self.where(child)} {name}: from goes alone')
                if params:
                    # rcl applies every -p after every --params-file: keep files first so
                    # the order written is the order applied.
                    raise LaunchFileError(f'{self.where(child)} {name}: a parameter file '
                                          'after a name/value parameter')
                file = Path(self.attr(child, 'from'))
                if not file.is_file():
                    raise LaunchFileError(f'{self.where(child)} {name}: parameter file '
                                          f'{file} does not exist')
                files.append(file)
            elif child.tag == 'param':
                params.append((self.attr(child, 'name'), self.attr(child, 'value')))
            elif child.tag == 'remap':
                remaps.append((self.attr(child, 'from'), self.attr(child, 'to')))
            else:
                raise LaunchFileError(f'{self.where(child)} is not allowed in <node>')
        args = tuple(self.attr(element, 'args', '').split())
        launch = NodeLaunch(package, executable, name, namespace, tuple(files), tuple(params),
                            tuple(remaps), args, dict(env), self.flag(element, 'respawn', False),
                            delay_s)
        launch.executable_path({**self.env, **env})  # an uninstalled one is refused here
        return launch
