"""The workspace's dependency rule, checked on the source (docs/architecture.md).

An AST scan of every module under ``ros_ws/src/<package>/<package>/`` (no import is run), so
the test is fast and names every violation with its file and line:

1. ``sgi_dem`` and ``sgi_analysis`` are ROS-free: they import no ROS package (rclpy, message
   and service packages), neither directly nor through any workspace module they import,
   and of the workspace only ``sgi_common`` - never ``sgi_common.ros``.
2. ``sgi_common`` is the bottom layer: outside ``sgi_common.ros`` it imports no ROS package
   (directly or through ``sgi_common.ros``) and nothing of the workspace but itself.
3. No module imports a command-line module. A CLI module is one named ``cli`` or ``*_cli``,
   or the target of a ``console_scripts`` entry point in the package's ``setup.py`` that is
   not a node (a node's module is named ``*_node``). Their code belongs in a core module
   both the CLI and the importer use.
4. No import cycles between modules (imports inside ``if TYPE_CHECKING:`` do not count; an
   import inside a function does, since it is still a dependency of the module).
5. Packages are layered (:data:`LAYERS`): a package imports only packages of lower layers,
   so the packages of one layer are independent of each other.

Tests are not scanned: they may import anything, CLIs included.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

SRC = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
ROS_FREE_PACKAGES = ('sgi_dem', 'sgi_analysis')
# The package layers of docs/architecture.md, bottom first.
LAYERS = (
    ('sgi_common',),
    ('sgi_dem', 'sgi_recording', 'sgi_analysis', 'sgi_bridge', 'sgi_control', 'sgi_bringup'),
    ('sgi_release',),
    ('sgi_sim',),
)
COMMON = 'sgi_common'
COMMON_ROS = 'sgi_common.ros'
# Top-level names of ROS 2 Python packages (besides every *_msgs / *_srvs package).
ROS_TOP_LEVEL = frozenset({
    'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosidl_runtime_py', 'rosbag2_py',
    'launch', 'launch_ros', 'ament_index_python', 'rosgraph_msgs', 'rpyutils',
    'message_filters', 'tf2_ros'})


@dataclass(frozen=True)
class Import:
    """One import statement's resolved target in the importing module."""

    importer: str  # dotted module name
    target: str  # dotted module name (a workspace module, or the name as written)
    line: int
    workspace: bool  # target is a module of ros_ws/src


def is_ros(name: str) -> bool:
    """True for a module of a ROS 2 package (rclpy, message, service and ROS tool packages)."""
    top = name.split('.')[0]
    return top in ROS_TOP_LEVEL or top.endswith(('_msgs', '_srvs', '_interfaces'))


def discover_modules() -> dict[str, Path]:
    """Every workspace module: dotted name -> file (``pkg/__init__.py`` is ``pkg``)."""
    modules = {}
    for package_dir in sorted(p for p in SRC.iterdir() if (p / 'setup.py').is_file()):
        root = package_dir / package_dir.name
        for path in sorted(root.rglob('*.py')):
            if '__pycache__' in path.parts:
                continue
            parts = list(path.relative_to(package_dir).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            modules['.'.join(parts)] = path
    return modules


MODULES = discover_modules()


def _is_package(module: str) -> bool:
    return MODULES[module].name == '__init__.py'


def _type_checking_lines(tree: ast.Module) -> set[int]:
    """Line numbers inside ``if TYPE_CHECKING:`` blocks (imports there are for annotations)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else getattr(test, 'attr', None)
            if name == 'TYPE_CHECKING':
                for child in node.body:
                    lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
    return lines


def _resolve(name: str) -> str | None:
    """The longest workspace module that ``name`` is or lies in, else None."""
    parts = name.split('.')
    while parts:
        candidate = '.'.join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def imports_of(module: str) -> list[Import]:
    """The imports of one module, resolved to workspace modules where they are ones."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_checking_lines(tree)
    package = module if _is_package(module) else module.rpartition('.')[0]
    found = []
    for node in ast.walk(tree):
        if getattr(node, 'lineno', None) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split('.')
                if node.level > 1:
                    base_parts = base_parts[:-(node.level - 1)]
                base = '.'.join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ''
            # ``from pkg import name``: the submodule pkg.name if there is one, else pkg.
            names = [f'{base}.{alias.name}' if f'{base}.{alias.name}' in MODULES else base
                     for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name)
            if target is not None and target != module:
                found.append(Import(module, target, node.lineno, True))
            elif target is None:
                found.append(Import(module, name, node.lineno, False))
    return found


GRAPH = {module: imports_of(module) for module in MODULES}


def _with_parents(module: str) -> list[str]:
    """The module and the packages Python initialises before it (``a``, ``a.b``, ``a.b.c``)."""
    parts = module.split('.')
    return [p for p in ('.'.join(parts[:i]) for i in range(1, len(parts) + 1)) if p in MODULES]


def ros_chain(module: str) -> list[str] | None:
    """A chain ``module -> ... -> <ROS package>`` through workspace imports, else None."""
    seen = {module}
    queue = [(module, [module])]
    while queue:
        current, chain = queue.pop(0)
        for imp in GRAPH[current]:
            if not imp.workspace:
                if is_ros(imp.target):
                    return [*chain, f'{imp.target} (line {imp.line})']
                continue
            for step in _with_parents(imp.target):
                if step not in seen:
                    seen.add(step)
                    queue.append((step, [*chain, step]))
    return None


def _where(imp: Import) -> str:
    return f'{MODULES[imp.importer].relative_to(SRC)}:{imp.line}'


def _report(violations: list[str], rule: str) -> None:
    assert not violations, f'{len(violations)} violation(s) of "{rule}":\n  ' + \
        '\n  '.join(sorted(violations))


def _in_package(module: str, package: str) -> bool:
    return module == package or module.startswith(package + '.')


def test_the_scan_sees_the_workspace():
    """The scan must find the packages and real imports, or every rule below passes vacuously."""
    for package in ('sgi_common', 'sgi_dem', 'sgi_analysis', 'sgi_sim', 'sgi_bridge'):
        assert package in MODULES, f'{package} not found under {SRC}'
    assert any(imp.target == 'rclpy' or imp.target.startswith('rclpy.')
               for imps in GRAPH.values() for imp in imps), 'no module imports rclpy?'
    assert any(imp.workspace and _in_package(imp.target, COMMON)
               for imp in GRAPH['sgi_dem.trial']), 'sgi_dem.trial imports no sgi_common?'


@pytest.mark.parametrize('package', ROS_FREE_PACKAGES)
def test_ros_free_package_imports_only_sgi_common_and_no_ros(package):
    violations = []
    for module in (m for m in MODULES if _in_package(m, package)):
        for imp in GRAPH[module]:
            if imp.workspace and not (_in_package(imp.target, package)
                                      or _in_package(imp.target, COMMON)):
                violations.append(f'{_where(imp)} {module} imports {imp.target} '
                                  f'(only {package} and sgi_common are allowed)')
            elif imp.workspace and _in_package(imp.target, COMMON_ROS):
                violations.append(f'{_where(imp)} {module} imports {imp.target} '
                                  '(sgi_common.ros is the ROS layer)')
        chain = ros_chain(module)
        if chain is not None:
            violations.append(f'{MODULES[module].relative_to(SRC)} {module} reaches ROS: '
                              + ' -> '.join(chain))
    _report(violations, f'{package} is ROS-free and depends only on sgi_common')


def test_sgi_common_outside_its_ros_layer_is_ros_free_and_the_bottom_layer():
    violations = []
    for module in (m for m in MODULES if _in_package(m, COMMON)):
        if _in_package(module, COMMON_ROS):
            continue
        for imp in GRAPH[module]:
            if imp.workspace and not _in_package(imp.target, COMMON):
                violations.append(f'{_where(imp)} {module} imports {imp.target} '
                                  '(sgi_common depends on no other workspace package)')
        chain = ros_chain(module)
        if chain is not None:
            violations.append(f'{MODULES[module].relative_to(SRC)} {module} reaches ROS: '
                              + ' -> '.join(chain))
    _report(violations, 'sgi_common outside sgi_common.ros imports no ROS package')


def _console_script_modules() -> dict[str, str]:
    """Module of each console-script entry point -> the executable's name."""
    scripts = {}
    for setup in sorted(SRC.glob('*/setup.py')):
        tree = ast.parse(setup.read_text(), filename=str(setup))
        for node in ast.walk(tree):
            if isinstance(node, ast.keyword) and node.arg == 'entry_points':
                entry_points = ast.literal_eval(node.value)
                for spec in entry_points.get('console_scripts', []):
                    name, _, target = (s.strip() for s in spec.partition('='))
                    scripts[target.partition(':')[0].strip()] = name
    return scripts


def cli_modules() -> dict[str, str]:
    """Every CLI module -> why it is one."""
    found = {}
    for module, executable in _console_script_modules().items():
        if not module.rpartition('.')[2].endswith('_node'):
            found[module] = f'the {executable} executable'
    for module in MODULES:
        leaf = module.rpartition('.')[2]
        if leaf == 'cli' or leaf.endswith('_cli'):
            found.setdefault(module, 'named cli')
    return found


def test_the_cli_rule_sees_the_clis():
    clis = cli_modules()
    for module in ('sgi_dem.cli', 'sgi_analysis.report', 'sgi_sim.sim_campaign',
                   'sgi_release.trial_cli', 'sgi_recording.bag_recover'):
        assert module in clis, f'{module} not recognised as a CLI module: {sorted(clis)}'
    assert 'sgi_sim.sim_node' not in clis


def test_no_module_imports_a_cli_module():
    clis = cli_modules()
    violations = [f'{_where(imp)} {imp.importer} imports {imp.target} ({clis[imp.target]})'
                  for imps in GRAPH.values() for imp in imps
                  if imp.workspace and imp.target in clis]
    _report(violations, 'no module imports a CLI module')


def import_cycles() -> list[list[str]]:
    """Every strongly connected set of modules with more than one member (Tarjan)."""
    edges = {m: sorted({imp.target for imp in GRAPH[m] if imp.workspace}) for m in MODULES}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(start: str) -> None:
        # Iterative, so a deep import chain cannot hit the recursion limit.
        work = [(start, iter(edges[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges[child])))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        components.append(sorted(component))

    for module in MODULES:
        if module not in index:
            visit(module)
    return sorted(components)


def test_no_import_cycles():
    violations = []
    for component in import_cycles():
        members = set(component)
        lines = [f'{_where(imp)} {imp.importer} -> {imp.target}'
                 for m in component for imp in GRAPH[m]
                 if imp.workspace and imp.target in members]
        violations.append('cycle between ' + ', '.join(component) + ':\n    '
                          + '\n    '.join(lines))
    _report(violations, 'no import cycles between modules')


def test_the_cycle_finder_finds_a_cycle():
    """The finder itself, on a made-up graph: a -> b -> c -> a and a lone d."""
    global GRAPH, MODULES
    saved = GRAPH, MODULES
    try:
        MODULES = dict.fromkeys(('a', 'b', 'c', 'd'), Path('x.py'))
        GRAPH = {'a': [Import('a', 'b', 1, True)], 'b': [Import('b', 'c', 1, True)],
                 'c': [Import('c', 'a', 1, True)], 'd': [Import('d', 'a', 1, True)]}
        assert import_cycles() == [['a', 'b', 'c']]
    finally:
        GRAPH, MODULES = saved


def test_packages_import_only_lower_layers():
    layer_of = {package: n for n, layer in enumerate(LAYERS) for package in layer}
    packages = {module.split('.')[0] for module in MODULES}
    assert packages <= set(layer_of), f'packages without a layer: {packages - set(layer_of)}'
    violations = []
    for imps in GRAPH.values():
        for imp in imps:
            source, target = imp.importer.split('.')[0], imp.target.split('.')[0]
            if imp.workspace and source != target and layer_of[target] >= layer_of[source]:
                violations.append(f'{_where(imp)} {imp.importer} imports {imp.target} '
                                  f'({source}: layer {layer_of[source]}, {target}: layer '
                                  f'{layer_of[target]})')
    _report(violations, 'a package imports only packages of lower layers')
